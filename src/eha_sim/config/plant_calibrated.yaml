# Plant parameters fitted by `calibrate` (6 seeds, best at evaluation 43) on the
# proportional and switched-gain rows of thesis Tables 6.1-6.14 and appendix E's swept sines; cost 8.565
# (6.836 tables + 1.729 appendix E). See config/README.md for the
# fitted parameters. The fuzzy results were not used. Regenerate: ros2 run eha_sim calibrate
# Search: from the previous fit (cost 11.632 on 3 seeds) with the per-event breakaway draw
# off, v_s = 3e-4 m/s, tau_f = 6 s, F_s = 18 N, xi = 1.5e-13 and initial_pressure = 0.7 MPa
# set by hand from the physics (config/README.md), calibrate --seeds 3 --simplex 0.1: 511
# evaluations, cost 8.390; then calibrate --seeds 6 --simplex 0.04: 160 evaluations from
# 10.682 to the cost above (6 seeds).
area: 0.000505
mass: 20.0
viscous_friction: 760.0
bulk_modulus: 210000000.0
volume: 6.1e-05
pump_displacement: 1.6925e-07
cross_port_leakage: 1.5051218326414423e-13
leakage: 2.0e-15
stroke: 0.12
accumulator_pressure: 480000.0
initial_pressure: 701860.0968090388
relief_pressure: 10000000.0
motor_gain: 40.55
gv_numerator_s: 0.2779
gv_denominator_s2: 5.78e-05
gv_denominator_s: 0.01061
max_motor_speed_rpm: 4000.0
motor_deadband: 3.0394599767864436e-05
motor_low_speed_voltage: 1.5619988851303836e-05
motor_static_friction: 0.11115140749999403
motor_coulomb_friction: 0.06997481955268134
pump_tooth_count: 12
pump_flow_ripple: 0.0
tooth_dip_compliance: 5.288186038053224e-15
coulomb_friction: 3.058930360992194
static_friction: 18.1545232282664
stribeck_velocity: 0.000300244651304623
friction_memory_time: 6.420792403116233
presliding_stiffness: 9964083356.368044
quadratic_friction: 0.0
pressure_friction: 0.0
static_friction_spread_run: 0.3403074189397368
static_friction_spread_event: 0.001008153959349549
spring_attached: false
spring_rate: 9880.0
spring_offset: -11.4
spring_contact_position: 0.0
bias_force: 0.0
initial_position: 0.06
input_mode: digital
analog_noise_rms: 0.008
analog_noise_bandwidth: 500.0
encoder_resolution: 5.0e-08
encoder_preset: 0
encoder_noise: 0.0
pressure_noise: 2000.0
speed_noise: 0.2
time_step: 0.0001
