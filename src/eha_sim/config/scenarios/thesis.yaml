# The thesis's test matrix (chapter 6, Tables 6.1-6.14; appendix D section 7; Fig. 6.1) as
# data. Add your own scenarios in a file of this shape and pass it with --scenarios FILE.
#
# Positions are on the actuator's stroke (0 to 0.12 m), which is also the encoder coordinate
# (preset 0 at the retracted end stop). Keys:
#   table            thesis table id in shared/reference/thesis-results.yaml (optional)
#   title            one line for reports
#   controllers      controllers to run (proportional, switched_gain, fuzzy, nonlinear_pi)
#   controller_parameters  optional overrides, e.g. {nonlinear_pi: {ki: 500}}
#   controller_variants    optional extra runs of a listed controller beside its own, each
#                    with these parameters, e.g. {fuzzy: [{motor_speed_threshold: 0.0}]}
#   start_position   load position at rest at t = 0 [m]
#   reference        {kind: step, amplitude [m], delay [s]} | {kind: sine, amplitude [m],
#                    frequency [Hz], bias [m], delay [s]} | {kind: hold}
#   load             {spring: bool, spring_contact_position [m], bias_force [N]}
#   plant            plant parameter overrides (PlantParameters field: value)
#   link             digital (SMT-BD1 over RS232, the thesis's chapter 6) | analog (+-10 V)
#   disturbances     list of {kind: force_pulse, start [s], duration [s], force [N]}
#   duration         run length [s]
#   metrics          {kind: step|sine|drift|disturbance, window [s], relative: bool}: what
#                    the report measures (relative: the step's own error, Table 6.12)
#
# The 1 s delay before each step is the thesis's ("delayed by one second to ensure any
# initial transients had died down"). Spring tests: the spring touches the load at 1 cm, so
# a 1 cm step compresses it by 1 cm (about 90 N), 3 cm by 3 cm (about 280 N), and the 2 cm
# bias of the sine tests gives 180 N +- 90 N (section 6.2: F = 9.88 N/mm x - 11.4 N).
scenarios:
  step_1cm:
    table: '6.1'
    title: 1 cm step, inertial load
    controllers: [proportional, switched_gain, fuzzy]
    # Section 5.8's "too slow" below 1 rpm: the fuzzy controller without its threshold.
    controller_variants: {fuzzy: [{motor_speed_threshold: 0.0}]}
    start_position: 0.01
    reference: {kind: step, amplitude: 0.01, delay: 1.0}
    duration: 10.0
    metrics: {kind: step, window: 1.0}
  step_5cm:
    table: '6.2'
    title: 5 cm step, inertial load
    controllers: [proportional, switched_gain, fuzzy]
    start_position: 0.01
    reference: {kind: step, amplitude: 0.05, delay: 1.0}
    duration: 10.0
    metrics: {kind: step, window: 1.0}
  step_100um:
    table: '6.3'
    title: 100 um step, inertial load
    controllers: [proportional, switched_gain, fuzzy]
    start_position: 0.01
    reference: {kind: step, amplitude: 100.0e-6, delay: 1.0}
    duration: 10.0
    metrics: {kind: step, window: 1.0}
  step_10um:
    table: '6.4'
    title: 10 um step, inertial load
    controllers: [proportional, switched_gain, fuzzy]
    # Section 5.8's "too slow" below 1 rpm: the fuzzy controller without its threshold.
    controller_variants: {fuzzy: [{motor_speed_threshold: 0.0}]}
    start_position: 0.01
    reference: {kind: step, amplitude: 10.0e-6, delay: 1.0}
    duration: 10.0
    metrics: {kind: step, window: 1.0}
  step_1um:
    table: '6.5'
    title: 1 um step, inertial load
    controllers: [proportional, switched_gain, fuzzy]
    start_position: 0.01
    reference: {kind: step, amplitude: 1.0e-6, delay: 1.0}
    duration: 10.0
    metrics: {kind: step, window: 1.0}
  step_200nm:
    table: '6.6'
    title: 200 nm step, inertial load
    controllers: [proportional, switched_gain, fuzzy]
    start_position: 0.01
    reference: {kind: step, amplitude: 200.0e-9, delay: 1.0}
    duration: 10.0
    metrics: {kind: step, window: 1.0}
  sine_1cm_0.2hz:
    table: '6.7'
    title: 1 cm 0.2 Hz sine, inertial load (error at the peaks)
    controllers: [proportional, switched_gain, fuzzy]
    start_position: 0.06
    reference: {kind: sine, amplitude: 0.01, frequency: 0.2, bias: 0.06, delay: 1.0}
    duration: 16.0
    metrics: {kind: sine}
  sine_100um_0.2hz:
    table: '6.8'
    title: 100 um 0.2 Hz sine, inertial load (error at the peaks)
    controllers: [proportional, switched_gain, fuzzy]
    start_position: 0.06
    reference: {kind: sine, amplitude: 100.0e-6, frequency: 0.2, bias: 0.06, delay: 1.0}
    duration: 16.0
    metrics: {kind: sine}
  spring_step_1cm:
    table: '6.9'
    title: 1 cm step against the spring (90 N at the end)
    controllers: [proportional, switched_gain, fuzzy]
    start_position: 0.01
    load: {spring: true, spring_contact_position: 0.01}
    reference: {kind: step, amplitude: 0.01, delay: 1.0}
    duration: 10.0
    metrics: {kind: step, window: 2.0}
  spring_step_3cm:
    table: '6.10'
    title: 3 cm step against the spring (280 N at the end)
    controllers: [proportional, switched_gain, fuzzy]
    start_position: 0.01
    load: {spring: true, spring_contact_position: 0.01}
    reference: {kind: step, amplitude: 0.03, delay: 1.0}
    duration: 10.0
    metrics: {kind: step, window: 2.0}
  spring_step_100um_bias_3cm:
    table: '6.11'
    title: 100 um step at a 3 cm spring bias (280 N)
    controllers: [proportional, switched_gain, fuzzy]
    start_position: 0.04
    load: {spring: true, spring_contact_position: 0.01}
    reference: {kind: step, amplitude: 100.0e-6, delay: 1.0}
    duration: 10.0
    metrics: {kind: step, window: 2.0}
  spring_step_10um_bias_3cm:
    table: '6.12'
    title: 10 um step at a 3 cm spring bias (280 N)
    controllers: [proportional, switched_gain, fuzzy]
    start_position: 0.04
    load: {spring: true, spring_contact_position: 0.01}
    reference: {kind: step, amplitude: 10.0e-6, delay: 1.0}
    duration: 10.0
    metrics: {kind: step, window: 1.0, relative: true}  # the table's "relative error"
  spring_sine_1cm_bias_2cm:
    table: '6.13'
    title: 1 cm 0.2 Hz sine at a 2 cm spring bias (180 +- 90 N)
    controllers: [proportional, switched_gain, fuzzy]
    start_position: 0.03
    load: {spring: true, spring_contact_position: 0.01}
    reference: {kind: sine, amplitude: 0.01, frequency: 0.2, bias: 0.03, delay: 1.0}
    duration: 16.0
    metrics: {kind: sine}
  spring_sine_100um_bias_2cm:
    table: '6.14'
    title: 100 um 0.2 Hz sine at a 2 cm spring bias (180 N)
    controllers: [proportional, switched_gain, fuzzy]
    start_position: 0.03
    load: {spring: true, spring_contact_position: 0.01}
    reference: {kind: sine, amplitude: 100.0e-6, frequency: 0.2, bias: 0.03, delay: 1.0}
    duration: 16.0
    metrics: {kind: sine}
  paper_step_10mm:
    title: 10 mm proportional step with the earlier 1 um encoder (appendix D Figs. 8-9)
    controllers: [proportional]
    start_position: 0.01
    plant: {encoder_resolution: 1.0e-6}
    reference: {kind: step, amplitude: 0.01, delay: 1.0}
    duration: 10.0
    metrics: {kind: step, window: 1.0}
  paper_nonlinear_pi:
    title: 10 mm steps with the nonlinear PI controller, Ki 0/500/1000/1500 (appendix D Fig. 11)
    controllers: [nonlinear_pi]
    controller_sweep: {nonlinear_pi: {ki: [0.0, 500.0, 1000.0, 1500.0]}}
    start_position: 0.01
    plant: {encoder_resolution: 1.0e-6}
    reference: {kind: step, amplitude: 0.01, delay: 1.0}
    duration: 10.0
    metrics: {kind: step, window: 1.0}
  paper_switched_gain_1um:
    title: 1 um step with the switched-gain controller, 1 um encoder (appendix D Fig. 15)
    controllers: [switched_gain]
    start_position: 0.01
    plant: {encoder_resolution: 1.0e-6}
    reference: {kind: step, amplitude: 1.0e-6, delay: 1.0}
    duration: 6.0
    metrics: {kind: step, window: 1.0}
  paper_hammer:
    title: three 40 N hammer blows while holding position (appendix D Fig. 16)
    controllers: [switched_gain, proportional, fuzzy]
    start_position: 0.03
    reference: {kind: hold}
    disturbances:
      - {kind: force_pulse, start: 2.0, duration: 0.01, force: 40.0}
      - {kind: force_pulse, start: 4.0, duration: 0.01, force: -40.0}
      - {kind: force_pulse, start: 6.0, duration: 0.01, force: 40.0}
    duration: 9.0
    metrics: {kind: disturbance, band: 1.0e-6}
  drift_analog:
    title: open loop, zero input over the analog +-10 V line (Fig. 6.1, solid)
    controllers: [open_loop]
    start_position: 0.06
    link: analog
    reference: {kind: hold}
    duration: 10.0
    metrics: {kind: drift}
  drift_digital:
    title: open loop, zero input over the digital RS232 link (Fig. 6.1, dashed)
    controllers: [open_loop]
    start_position: 0.06
    link: digital
    reference: {kind: hold}
    duration: 10.0
    metrics: {kind: drift}
