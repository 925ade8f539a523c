# Chamber pressure difference from a differential pressure transducer (not on the thesis's
# rig: the sensor a load-compensating controller needs).
std_msgs/Header header         # stamp: time of the sample; frame_id: eha_load
float64 pressure_difference    # p1 - p2 [Pa], positive pushes the rod out
