# Plant parameters fitted by `calibrate` (3 seeds, 1 evaluations) on the
# proportional and switched-gain rows of thesis Tables 6.1-6.14 and appendix E's swept sines; cost 19.388
# (17.456 tables + 1.932 appendix E). See config/README.md for the
# fitted parameters. The fuzzy results were not used. Regenerate: ros2 run eha_sim calibrate
# Search: calibrate --seeds 3 --evaluations 70 --start (memory and motor friction on);
# its best point (printed to 3 digits) re-scored with --evaluations 1 --start <that point>.
area: 0.000505
mass: 20.0
viscous_friction: 760.0
bulk_modulus: 210000000.0
volume: 6.1e-05
pump_displacement: 1.6925e-07
cross_port_leakage: 1.8599999999999996e-13
leakage: 2.0e-15
stroke: 0.12
accumulator_pressure: 480000.0
initial_pressure: 2000000.0
relief_pressure: 10000000.0
motor_gain: 40.55
gv_numerator_s: 0.2779
gv_denominator_s2: 5.78e-05
gv_denominator_s: 0.01061
max_motor_speed_rpm: 4000.0
motor_deadband: 2.520000000000001e-05
motor_low_speed_voltage: 1.2600000000000003e-05
motor_static_friction: 0.0644
motor_coulomb_friction: 0.0644
pump_tooth_count: 12
pump_flow_ripple: 0.0
tooth_dip_compliance: 5.2099999999999896e-15
coulomb_friction: 1.8
static_friction: 13.099999999999998
stribeck_velocity: 0.00011499999999999996
friction_memory_time: 1.91
quadratic_friction: 0.0
pressure_friction: 0.0
static_friction_spread_run: 0.274
static_friction_spread_event: 0.1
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
