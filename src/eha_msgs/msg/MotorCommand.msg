# Motor speed demand from the controller to the SMT-BD1 amplifier.
# The demand is in volts, the controller's own quantity (the thesis's u, +-10 V, the range of
# the amplifier's analog input). The amplifier's units are the amplifier node's: it scales
# the volts by 400 rpm/V into the speed word of its CV frames under its own parameter
# negative_encoding (AmplifierStatus.last_word is the word it sent). No rpm is carried: it is
# demand_volts times 400 rpm/V, and threshold_raised reports the law's rpm threshold.
std_msgs/Header header   # stamp: time the controller computed the demand
float64 demand_volts     # amplifier input demand after clamping [V], range -10 to 10
bool clamped             # the controller output was clamped to +-10 V
bool threshold_raised    # a demand below the motor-speed threshold was raised to it
bool safety_stop         # 0 V of a latched fault, missing readings or a stop: sent at once
