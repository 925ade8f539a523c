# Raw 32-bit counter of the simulated ISC3N card, published by the simulator for the
# encoder node's sim backend (it plays the role of the scale's quadrature signal).
std_msgs/Header header   # stamp: simulated time the count was sampled
uint32 count             # counter value including the preset [counts], wraps at 2^32
