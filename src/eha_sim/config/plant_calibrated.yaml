# Plant parameters fitted by `calibrate` (10 seeds, best at evaluation 1) on the
# proportional and switched-gain rows of thesis Tables 6.1-6.14 and appendix E's swept sines; cost 5.261
# (4.545 tables + 0.716 appendix E). See config/README.md for the
# fitted parameters. The fuzzy results were not used. Regenerate: ros2 run eha_sim calibrate
# Search: the previous fit (Nelder-Mead fits, then v_s 1.5e-4 m/s and tau_f 12.8 s chosen on
# seeds 11-30, directional memory lambda_r 1 chosen on seeds 1-50, the pump's breakaway rising
# with pressure, 7e-7 V/Pa, chosen on seeds 1-50, the start contact state 0.6 with F_s 22 N and
# a run spread of 0.2 chosen on seeds 1-50; config/README.md) with slip weakening added:
# slip_weakening_force 0 -> 1 N within slip_weakening_distance 1 um, chosen over 0.5-1.5 N and
# 0.5-2 um on seeds 3001-3100 (there cost 5.219 -> 4.578 = 3.862 tables + 0.716 appendix E);
# seeds 1001-1100 and 2001-2100 checked it afterwards. On seeds 1-10 it costs more (4.702 ->
# 5.261): 10 seeds scatter by that much. Cost above: calibrate --start <that set> --seeds 10
# --evaluations 1.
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
motor_static_friction: 0.105
motor_coulomb_friction: 0.06997481955268134
motor_pressure_breakaway: 6.999999999999997e-07
pump_tooth_count: 12
pump_flow_ripple: 0.0
tooth_dip_compliance: 5.288186038053224e-15
pump_rest_slip: 0.0
pump_lift_speed: 1.0
turbulent_slip_fraction: 0.0
turbulent_slip_reference: 554000.0
turbulent_slip_transition: 10000.0
coulomb_friction: 3.058930360992194
static_friction: 22.000000000000004
stribeck_velocity: 0.00015000000000000004
friction_memory_time: 12.799999999999999
reversal_contact_state: 1.0
initial_contact_state: 0.6
slip_weakening_force: 1.0
slip_weakening_distance: 1.0e-06
presliding_stiffness: 9964083356.368044
quadratic_friction: 0.0
pressure_friction: 0.0
velocity_strengthening_force: 0.0
velocity_strengthening_speed: 2.0e-06
static_friction_spread_run: 0.2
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
pressure_resolution: 534.0
speed_noise: 0.2
time_step: 0.0001
