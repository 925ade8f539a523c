# State of the position controller at one 1 kHz tick.
std_msgs/Header header   # stamp: time of the tick
string controller        # proportional | switched_gain | fuzzy | nonlinear_pi
float64 reference        # demanded load position [m]
float64 position         # measured load position used for this tick [m]
builtin_interfaces/Time position_stamp  # stamp of the encoder reading used (latency)
float64 error            # reference - position [m]
float64 gain             # proportional gain Kp in effect [V/m]
float64 integral         # integrator contribution (nonlinear_pi only, else 0) [V]
float64 output           # control output u sent as the motor demand [V]
bool fault               # a latched fault holds the output at 0 V
string fault_reason      # why the fault latched, empty when none
