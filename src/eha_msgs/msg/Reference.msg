# External position reference for the controller (parameter reference:=topic).
std_msgs/Header header   # stamp: time the reference applies from
float64 position         # demanded load position [m]
