# Motor speed demand from the controller to the SMT-BD1 amplifier.
std_msgs/Header header   # stamp: time the controller computed the demand
float64 demand_volts     # amplifier input demand after clamping [V], range -10 to 10
float64 speed_rpm        # demanded motor speed [rpm] (400 rpm per volt, SMT-BD1 device unit)
uint16 speed_word        # the 16-bit word the amplifier will get in its CV frame [bits]
bool clamped             # the controller output was clamped to +-10 V
bool threshold_raised    # a speed below the motor-speed threshold was raised to it
