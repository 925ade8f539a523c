# Plant parameters fitted by `calibrate` (3 seeds, best at evaluation 344 of 365) on the
# proportional and switched-gain rows of thesis Tables 6.1-6.14 and appendix E's swept sines; cost 11.632
# (9.811 tables + 1.821 appendix E). See config/README.md for the
# fitted parameters. The fuzzy results were not used. Regenerate: ros2 run eha_sim calibrate
# Search: calibrate --seeds 3 --simplex 0.1 from the previous fit (cost 19.388 with settling
# counted from the step, 17.475 on the run's clock): 26 evaluations with the old metric, then
# 365 with settling times on the run's clock.
area: 0.000505
mass: 20.0
viscous_friction: 760.0
bulk_modulus: 210000000.0
volume: 6.1e-05
pump_displacement: 1.6925e-07
cross_port_leakage: 1.8663647856809733e-13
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
motor_deadband: 2.569297024892261e-05
motor_low_speed_voltage: 1.2915172113861877e-05
motor_static_friction: 0.10241803260779439
motor_coulomb_friction: 0.06860814854455069
pump_tooth_count: 12
pump_flow_ripple: 0.0
tooth_dip_compliance: 5.295251123817415e-15
coulomb_friction: 3.036094870318876
static_friction: 13.696354099399926
stribeck_velocity: 0.00011864523842195636
friction_memory_time: 1.996051675202464
quadratic_friction: 0.0
pressure_friction: 0.0
static_friction_spread_run: 0.27752757459388006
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
