# Ground truth of the simulated plant (eha_sim), not available on hardware.
std_msgs/Header header          # stamp: simulated time
float64 position                # load position [m]
float64 velocity                # load velocity [m/s]
float64 pressure_1              # chamber C1 pressure [Pa]
float64 pressure_2              # chamber C2 pressure [Pa]
float64 pressure_difference     # pressure_1 - pressure_2 [Pa]
float64 pump_speed              # pump shaft angular velocity [rad/s]
float64 motor_speed_demand_rpm  # speed demand in effect at the amplifier [rpm]
float64 friction_force          # friction force on the load [N]
float64 external_force          # external force on the load (spring, hammer, bias) [N]
float64 flow_disturbance        # flow disturbance Qdis [m^3/s]
