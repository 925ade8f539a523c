# Parameters of the simulated graph, by node name: read by launch/sim.launch.py and by the
# `graph` command (eha_sim/graph.py), which start the same nodes with these names. Values
# not given here are the nodes' defaults; arguments after --ros-args override this file.
#
# Timeouts. The graph is four Python processes at 1 kHz on a general-purpose OS, not the
# thesis's real-time target. On a loaded machine a process is held up for several ms now
# and then, at times for tens of ms, rarely for a third of a second (measured on two shared
# cores: plant tick period p99 2.3 ms, max 12 ms; gaps in the encoder readings over 50 ms in
# about one 4 s run in three; whole-process stalls of 0.33 s inside a DDS write, which
# holds the Python interpreter). The controller rides out such a hiccup: no reading for
# encoder_timeout (8 ms) gives 0 V, a fresh one resumes, and only a gap longer than
# encoder_gap_latch (100 ms) latches its fault; the encoder and the controller run at their
# hardware defaults here, so a stopped plant or encoder is at 0 V within 15 ms. The
# amplifier's prompt_timeout is relaxed here, and only here, to 0.5 s.
plant:
  ros__parameters:
    # plant_config (default): share/eha_sim/config/plant_calibrated.yaml, the plant's
    # physics as fitted by `calibrate` (plant.yaml holds the uncalibrated sources).
    seed: 0                      # seed of the plant's random streams
    initial_position: 0.06       # load position at start [m], mid-stroke
    spring: false                # section 6.2 coil spring on the load
    spring_contact_position: 0.06  # where the spring starts to be compressed [m]
    link: digital                # RS232 speed word (section 3.1); analog: the +-10 V line
    tick: 0.001                  # real-time tick [s], the thesis's 1 kHz
    external_force: 0.0          # constant force on the load [N] (run time)
    flow_disturbance: 0.0        # Q_dis [m^3/s] (run time)
    hammer_force: 40.0           # ~/hammer blow [N] (run time)
    hammer_duration: 0.01        # ~/hammer blow duration [s] (run time)
encoder:
  ros__parameters:
    backend: sim                 # counter from /eha/sim/encoder_count
    sample_rate: 1000.0          # readings per second [Hz]
    stale_timeout: 0.005         # a count older than this is stale: not published [s]
amplifier:
  ros__parameters:
    port: ''                     # empty: the pty path the plant publishes
    speed_input: serial          # serial (CV frames); analog with plant link:=analog
    prompt_timeout: 0.5          # wait for ':' before a resend [s] (hardware: 0.1)
    autostart: true              # configure and activate at start-up
controller:
  ros__parameters:
    reference: hold              # hold where the load is at the first reading
    encoder_timeout: 0.008       # no reading for longer: 0 V until a fresh one [s]
    encoder_gap_latch: 0.1       # no reading for longer: the fault latches [s]
