# Parameters of the controller node (eha_controller/controller_node.py), the node's defaults.
# Not set here, on purpose:
#   controller             each executable (fuzzy, proportional, switched_gain, nonlinear_pi,
#                          load_compensated) sets its own default; a value here would override
#                          it for all.
#   motor_speed_threshold  its default follows the law: 1 rpm for fuzzy (section 5.8), 0 (off)
#                          for the others; a value here would fix it for every law.
#   ki, integrator_threshold
#                          their defaults follow the law: 500 V/(m s) and 5 um for nonlinear_pi
#                          (appendix D 7.2), 3000 V/(m s) and 20 um for load_compensated
#                          (docs/beyond-load.md).
#   reference_position, reference_start_position, reference_bias
#                          default NaN: where the load is when the reference starts (the first
#                          encoder reading at start-up).
controller:
  ros__parameters:
    # Law parameters (laws.py); each law reads the ones it has.
    kp: 585.0                        # proportional gain K_P [V/m] (section 4.1)
    switched_gain: 3000.0            # added to kp while |error| < switched_gain_threshold [V/m]
    switched_gain_threshold: 5.0e-6  # [m] (section 4.2)
    fis_file: ''                     # fuzzy: Sugeno/Mamdani system (.fis/.yaml); '': config/eha_fuzzy.fis
    fis_output: gain                 # fuzzy: the system's output is the gain [V/m] or the control [V]
    # Reference: hold | step | sine | topic (/eha/reference, eha_msgs/Reference).
    reference: hold
    reference_amplitude: 0.0         # step or sine amplitude [m]
    reference_delay: 1.0             # from the first encoder reading to the step/sine [s]
    reference_frequency: 0.2         # sine frequency [Hz] (section 6.1)
    stroke_min: 0.0                  # references outside [stroke_min, stroke_max] are refused [m]
    stroke_max: 0.12                 # the 12 cm stroke (section 7.1)
    # Safety. A reading farther than stroke_margin outside [stroke_min, stroke_max], one that
    # moved faster than max_plausible_speed since the previous one (plus one count) or a
    # NaN/infinite one latches a fault that holds 0 V until ~/reset_fault.
    # max_plausible_speed [m/s] defaults to 2 x the rod speed at full pump flow
    # (eha_common.actuator: 4000 rpm x D_p / A = 0.140 m/s), the encoder's rule too.
    stroke_margin: 0.005             # [m]
    # No reading for longer than encoder_timeout: 0 V until a fresh one comes; no reading for
    # longer than encoder_gap_latch: the fault latches.
    encoder_timeout: 0.008           # eight samples at 1 kHz: a stop is seen within 10 ms [s]
    encoder_gap_latch: 0.1           # [s]
    rate: 1000.0                     # tick rate [Hz] (read-only)
