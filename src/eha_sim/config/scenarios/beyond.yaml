# Beyond the thesis: positioning under the spring's load (its chapter 7's open problem).
# The spring tests of Tables 6.9-6.14 (as in thesis.yaml), Table 6.12's test judged by its
# steady-state error too (its table's relative error counts the start for a law that holds
# the bias), and a 280 N hold of 60 s, each with the thesis's three controllers and
# load_compensated (docs/beyond-load.md). Run with
#   experiment --scenarios <this file> --no-live
# and over the simulator's parameter uncertainty with `robustness`. Keys: thesis.yaml's.
# load_compensated without the pressure sensor: its droop before the integrator acts is the
# proportional controller's 22 um (29 um at +30 % leakage), so the integrator acts within 40 um.
without_sensor: &without_sensor {pressure_sensor: ignored, integrator_threshold: 40.0e-6}
scenarios:
  spring_step_1cm:
    table: '6.9'
    title: 1 cm step against the spring (90 N at the end)
    controllers: [proportional, switched_gain, fuzzy, load_compensated]
    start_position: 0.01
    load: {spring: true, spring_contact_position: 0.01}
    reference: {kind: step, amplitude: 0.01, delay: 1.0}
    duration: 10.0
    metrics: {kind: step, window: 2.0}
  spring_step_3cm:
    table: '6.10'
    title: 3 cm step against the spring (280 N at the end)
    controllers: [proportional, switched_gain, fuzzy, load_compensated]
    controller_variants: {load_compensated: [*without_sensor]}
    start_position: 0.01
    load: {spring: true, spring_contact_position: 0.01}
    reference: {kind: step, amplitude: 0.03, delay: 1.0}
    duration: 10.0
    metrics: {kind: step, window: 2.0}
  spring_step_100um_bias_3cm:
    table: '6.11'
    title: 100 um step at a 3 cm spring bias (280 N)
    controllers: [proportional, switched_gain, fuzzy, load_compensated]
    controller_variants: {load_compensated: [*without_sensor]}
    start_position: 0.04
    load: {spring: true, spring_contact_position: 0.01}
    reference: {kind: step, amplitude: 0.0001, delay: 1.0}
    duration: 10.0
    metrics: {kind: step, window: 2.0}
  spring_step_10um_bias_3cm:
    table: '6.12'
    title: 10 um step at a 3 cm spring bias (280 N)
    controllers: [proportional, switched_gain, fuzzy, load_compensated]
    start_position: 0.04
    load: {spring: true, spring_contact_position: 0.01}
    reference: {kind: step, amplitude: 1.0e-05, delay: 1.0}
    duration: 10.0
    metrics: {kind: step, window: 1.0, relative: true}
  spring_step_10um_bias_3cm_steady_state:
    title: 10 um step at a 3 cm spring bias (280 N), steady-state error (Table 6.12's test)
    controllers: [proportional, switched_gain, fuzzy, load_compensated]
    controller_variants: {load_compensated: [*without_sensor]}
    start_position: 0.04
    load: {spring: true, spring_contact_position: 0.01}
    reference: {kind: step, amplitude: 1.0e-05, delay: 1.0}
    duration: 10.0
    metrics: {kind: step, window: 2.0}
  spring_sine_1cm_bias_2cm:
    table: '6.13'
    title: 1 cm 0.2 Hz sine at a 2 cm spring bias (180 +- 90 N)
    controllers: [proportional, switched_gain, fuzzy, load_compensated]
    start_position: 0.03
    load: {spring: true, spring_contact_position: 0.01}
    reference: {kind: sine, amplitude: 0.01, frequency: 0.2, bias: 0.03, delay: 1.0}
    duration: 16.0
    metrics: {kind: sine}
  spring_sine_100um_bias_2cm:
    table: '6.14'
    title: 100 um 0.2 Hz sine at a 2 cm spring bias (180 N)
    controllers: [proportional, switched_gain, fuzzy, load_compensated]
    start_position: 0.03
    load: {spring: true, spring_contact_position: 0.01}
    reference: {kind: sine, amplitude: 0.0001, frequency: 0.2, bias: 0.03, delay: 1.0}
    duration: 16.0
    metrics: {kind: sine}
  spring_hold_280n_60s:
    title: 100 um step at a 3 cm spring bias, then a 60 s hold at 280 N
    controllers: [proportional, switched_gain, fuzzy, load_compensated]
    controller_variants: {load_compensated: [*without_sensor]}
    start_position: 0.04
    load: {spring: true, spring_contact_position: 0.01}
    reference: {kind: step, amplitude: 100.0e-6, delay: 1.0}
    duration: 61.0
    metrics: {kind: step, window: 55.0}
