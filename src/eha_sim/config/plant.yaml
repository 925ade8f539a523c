# Nonlinear EHA plant parameters (eha_sim.plant.model.PlantParameters), SI units. These are
# the defaults; test_plant.py checks that this file and the dataclass agree. "Thesis" means
# shared/reference/eha-thesis.md; "guess" marks an engineering estimate that the thesis
# does not give. The model: docs/plant-model.md; the fitted set: plant_calibrated.yaml
# (written by calibrate, its choices in README.md).

# Hydraulics and load, Table 2.1 (starred values there come from Chinniah's Kalman filter).
area: 5.05e-4                 # A (m^2), Table 2.1
mass: 20.0                    # M (kg), Table 2.1
viscous_friction: 760.0       # B (N s/m), Table 2.1 (Chinniah)
bulk_modulus: 2.1e+8          # beta_e (Pa), Table 2.1 (Chinniah)
volume: 6.1e-5                # V0 (m^3), Table 2.1: pipe plus mean chamber volume; each
                              # chamber holds V0 +- A (x - stroke/2)
pump_displacement: 1.6925e-7  # Dp (m^3/rad), Table 2.1
cross_port_leakage: 1.5e-13   # xi (m^3/s/Pa), Table 2.1 (Chinniah)
leakage: 2.0e-15              # L (m^3/s/Pa), Table 2.1 (Chinniah); per chamber to the drain
                              # ports O3/O4, which makes appendix D Eq. 3's L/2 term
stroke: 0.12                  # end stops at 0 and 0.12 m, section 7.1 ("12 cm stroke")
accumulator_pressure: 4.8e+5  # make-up and drain pressure (Pa); appendix D gives the
                              # adjustable range 0.28-0.69 MPa, guess: mid-range
initial_pressure: 2.0e+6      # both chambers at reset (Pa), guess. Appendix E Table 1's
                              # 308 rad/s matches the two-chamber stiffness (296 rad/s), not
                              # one chamber held at make-up pressure (209 rad/s), so the mean
                              # pressure sits above the make-up level; 2 MPa keeps both
                              # chambers above it up to the 1000 N of appendix D Eq. 15.
                              # It drains through L (time constant ~145 s), so p1 - p2
                              # drifts off mid-stroke (docs/plant-model.md)
relief_pressure: 1.0e+7       # crossover relief valve on |p1 - p2| (Pa), section 2.2 names
                              # the valve, guess: setting 10 MPa (5 kN)

# Motor/pump subsystem G_V(s) = (b1 s + Km) / (a2 s^2 + a1 s + 1), appendix E Eq. 1.
motor_gain: 40.55             # Km = kappa_v (rad/s/V), Table 2.1
gv_numerator_s: 0.2779        # b1 (rad/V), appendix E Eq. 1 / appendix D Eq. 2
gv_denominator_s2: 5.78e-5    # a2 (s^2), appendix E Eq. 1
gv_denominator_s: 1.061e-2    # a1 (s), appendix E Eq. 1; appendix D Eq. 2 prints 1.016e-2,
                              # but 1.061e-2 reproduces appendix E Eq. 4's s^2+183.6s+1.73e4
max_motor_speed_rpm: 4000.0   # section 3.1: Mavilor MA-30, +-4000 rpm (= +-10 V)
motor_deadband: 0.0           # input deadband (V), low-speed option, off here (fitted)
motor_low_speed_voltage: 0.0  # speed-loop gain roll-off below this input (V), off here (fitted)
motor_static_friction: 0.0    # motor+pump breakaway (V of demand step), off here (fitted
                              # against appendix E Table 1 below 0.35 V)
motor_coulomb_friction: 0.0   # motor+pump sliding friction (V), off here (fitted)
motor_pressure_breakaway: 0.0 # motor+pump breakaway rise per Pa of |p1 - p2| (V/Pa): a stopped
                              # pump's pressure-loaded gear faces, off here (fitted)

# Gear pump discrete delivery, section 6.2 "dips".
pump_tooth_count: 12          # tooth openings per revolution, guess (small gear pump)
pump_flow_ripple: 0.0         # kinematic flow ripple amplitude (fraction), guess: off, the
                              # thesis reports only the dips
tooth_dip_compliance: 2.834e-15  # m^3 lost per Pa of p_out - p_in per opening, from
                              # section 6.2's 0.5 um slip per tooth at 90 N:
                              # c = 2 A^2 0.5e-6 m / 90 N (docs/plant-model.md)
pump_rest_slip: 0.0           # m^3/s/Pa of slip the pump adds to xi with its shafts at rest
                              # on their journal bearings, fading as 1 / (1 + (omega/w_l)^2)
                              # as the bearings' hydrodynamic lift centres the gears (a gear
                              # pump's volumetric efficiency at low speed; section 5.8's "too
                              # slow" below 1 rpm), off here (not kept by the refit)
pump_lift_speed: 1.0          # w_l (rad/s) halving that slip, guess (with pump_rest_slip)
turbulent_slip_fraction: 0.0  # part of the cross-port leakage at the reference pressure that
                              # is turbulent, ~ sqrt(dp) (gear-pump loss models: Wilson 1950,
                              # McCandlish & Dorey 1984), the total there kept, off here
turbulent_slip_reference: 5.54e+5  # Pa where xi gives the whole slip: the spring tables' 280 N
                              # over A (Tables 6.10/6.11's droop pins xi there)
turbulent_slip_transition: 1.0e+4  # p_t (Pa) below which the turbulent part turns laminar,
                              # guess (with turbulent_slip_fraction)

# Load friction (rails and seals): breakaway, Stribeck decay, Coulomb, viscous B above.
coulomb_friction: 5.0         # F_c (N), guess: appendix E Table 1's extra damping at
                              # 0.35-1 V (1380 vs 760 N s/m) as Coulomb describing function
static_friction: 8.0          # F_s (N), guess: stick-slip of ~1 um (appendix D Fig. 12) and
                              # the ~1 um analog-noise wander of Fig. 6.1
stribeck_velocity: 1.0e-3     # v_s (m/s), guess
# Frictional memory, directional memory, slip weakening and pre-sliding go beyond the
# thesis (docs/plant-model.md); all off here, fitted in plant_calibrated.yaml.
friction_memory_time: 0.0     # tau_f (s): the breakaway rises with dwell time (ageing within
                              # tau_f at rest), a long move wipes it (within v_s tau_f)
reversal_contact_state: 0.0   # lambda_r: the contact state a load breaking away against its
                              # last sliding direction takes at least (fresh junctions)
initial_contact_state: 1.0    # lambda at the start of a run (with tau_f > 0): 1 = long at
                              # rest, aged; lower = moved into place shortly before (the
                              # thesis waits 1 s before each step for the start's transients)
slip_weakening_force: 0.0     # dF (N): a slide from rest loses dF of its holding friction
                              # within D_w of slip and has it back when it sticks
slip_weakening_distance: 1.0e-6  # D_w (m), guess (with tau_f > 0 and dF > 0)
presliding_stiffness: 0.0     # k_p (N/m) of the contacts below breakaway: a held load
                              # creeps by F / k_p; 0 = held rigidly
quadratic_friction: 0.0       # N s^2/m^2 for a v|v| term (Fig. 2.10 parabola), off: B is
                              # Chinniah's linear fit of that curve
pressure_friction: 0.0        # seal friction per N of hydraulic force (fraction), off
velocity_strengthening_force: 0.0  # F_v (N) the seals' friction rises by with sliding speed, off
velocity_strengthening_speed: 2.0e-6  # v_v (m/s) of that rise, 1 - exp(-|v| / v_v), guess
static_friction_spread_run: 0.1    # relative std of F_s drawn per run, guess
static_friction_spread_event: 0.1  # relative std of F_s drawn per sticking event, guess

# External load, section 6.2 coil spring (Force = 9.88 X_mm - 11.4 N while compressed).
spring_attached: false        # inertial load (section 6.1) by default
spring_rate: 9880.0           # N/m, section 6.2 regression slope 9.88 N/mm
spring_offset: -11.4          # N, section 6.2 regression intercept
spring_contact_position: 0.0  # m, where compression starts (set it to the test's start)
bias_force: 0.0               # bias chamber C3 force (N, + extends), section 2.2; unused
initial_position: 0.06        # m at reset, mid-stroke (where V1 = V2 = V0)

# Amplifier input, section 3.1 and Fig. 6.1.
input_mode: digital           # digital (RS232 speed word) or analog (+-10 V line)
analog_noise_rms: 0.008       # V RMS of the EMI pick-up, guess tuned so that zero input
                              # moves the load about 1 um in 10 s (Fig. 6.1) with the
                              # friction above
analog_noise_bandwidth: 500.0 # Hz, first-order band limit of that noise, guess

# Sensors.
encoder_resolution: 5.0e-8    # 50 nm per count, section 3.2
encoder_preset: 0             # ISC3N counter preset (counts), appendix A isc3n.c
encoder_noise: 0.0            # read-head noise (RMS counts), off
pressure_noise: 2000.0        # differential pressure signal noise (Pa RMS), guess
pressure_resolution: 534.0    # its step (Pa): 16 bits over a 0-350 bar transducer
speed_noise: 0.2              # motor speed signal noise (rad/s RMS), guess

# Integration.
time_step: 1.0e-4             # fixed internal step (s); test_plant.py shows convergence
