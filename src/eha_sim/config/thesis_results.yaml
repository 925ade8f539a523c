# Copy of shared/reference/thesis-results.yaml (the thesis's chapter 6 measurements for the
# proportional and switched-gain controllers), shipped so reports work outside this repo.
# Chapter 6 measured results of the EHA thesis (shared/reference/eha-thesis.md),
# mean and standard deviation over 10 repeated runs, for the proportional (PC)
# and switched-gain (SGC) controllers. The fuzzy controller's rows are withheld:
# they are the held-out validation set for the simulator.
# Units: settle_s seconds (to within +-50 nm of the final value), overshoot_pct
# percent of the step, error_nm / error_um steady-state error magnitude,
# discrete_nm the mean error rounded to the encoder's 50 nm increment.
tables:
  '6.1':
    test: step_1cm
    load: inertial
    switched:
      settle_s: [3.26, 0.76]
      overshoot_pct: [0.0176, 0.00652]
      error_nm: [133, 53.7]
      discrete_nm: [150, 50]
    proportional:
      settle_s: [3.4, 0.969]
      overshoot_pct: [-0.00265, 0.00315]
      error_nm: [400, 418]
      discrete_nm: [400, 400]
  '6.2':
    test: step_5cm
    load: inertial
    switched:
      settle_s: [4.07, 0.456]
      overshoot_pct: [0.0033, 0.0004]
      error_nm: [216, 57.7]
      discrete_nm: [200, 50]
    proportional:
      settle_s: [3.14, 0.393]
      overshoot_pct: [-0.0005, 0.000608]
      error_nm: [367, 284]
      discrete_nm: [350, 300]
  '6.3':
    test: step_100um
    load: inertial
    switched:
      settle_s: [2.68, 0.301]
      overshoot_pct: [1.75, 0.361]
      error_nm: [83.3, 57.7]
      discrete_nm: [100, 50]
    proportional:
      settle_s: [2.06, 0.169]
      overshoot_pct: [-1.48, 0.318]
      error_nm: [1650, 436]
      discrete_nm: [1650, 450]
  '6.4':
    test: step_10um
    load: inertial
    switched:
      settle_s: [3.93, 0.0802]
      overshoot_pct: [13.5, 0.5]
      error_nm: [50, 0]
      discrete_nm: [50, 25]
    proportional:
      settle_s: [1.96, 0.0355]
      overshoot_pct: [-11.0, 2.0]
      error_nm: [1167, 161]
      discrete_nm: [1150, 150]
  '6.5':
    test: step_1um
    load: inertial
    switched:
      error_nm: [217, 28.9]
      discrete_nm: [200, 50]
    proportional:
      error_nm: [750, 0]
      discrete_nm: [750, 0]
  '6.6':
    test: step_200nm
    load: inertial
    switched:
      error_nm: [83.3, 28.9]
      discrete_nm: [100, 50]
    proportional:
      error_nm: [200, 0]
      discrete_nm: [200, 25]
  '6.7':
    test: sine_1cm_0.2hz
    load: inertial
    units: um
    switched:
      error_um: [96.0, 0.808]
    proportional:
      error_um: [97.0, 0.5]
  '6.8':
    test: sine_100um_0.2hz
    load: inertial
    units: um
    switched:
      error_um: [1.02, 0.161]
    proportional:
      error_um: [2.3, 0.18]
  '6.9':
    test: step_1cm
    load: spring_90N
    units: um
    switched:
      error_um: [4.68, 3.54]
    proportional:
      error_um: [5.48, 1.01]
  '6.10':
    test: step_3cm
    load: spring_280N
    units: um
    switched:
      error_um: [18.23, 1.83]
    proportional:
      error_um: [18.1, 1.5]
  '6.11':
    test: step_100um_bias_3cm
    load: spring_280N
    units: um
    switched:
      error_um: [18.2, 1.73]
    proportional:
      error_um: [18.1, 1.2]
  '6.12':
    test: step_10um_bias_3cm
    load: spring_280N
    units: um
    switched:
      error_um: [3.98, 3.09]
    proportional:
      error_um: [5.58, 3.56]
  '6.13':
    test: sine_1cm_bias_2cm
    load: spring_180N
    units: um
    switched:
      error_um: [95.1, 5.06]
    proportional:
      error_um: [94.1, 2.88]
  '6.14':
    test: sine_100um_bias_2cm
    load: spring_180N
    units: um
    switched:
      error_um: [29.2, 13.7]
    proportional:
      error_um: [30.1, 3.34]
