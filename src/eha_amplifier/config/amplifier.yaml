# Parameters of the amplifier node (eha_amplifier/amplifier_node.py), the node's defaults.
amplifier:
  ros__parameters:
    # Serial device of the SMT-BD1, e.g. /dev/ttyS0. Empty: wait for the pty path the
    # simulated plant publishes (latched) on /eha/sim/serial_port.
    port: ''
    # Age of the newest demand after which 0 rpm (CV0000) is sent [s].
    watchdog_time: 0.020
    # Wait for the ':' prompt after a frame before resending it [s], and the resends
    # allowed before the link faults.
    prompt_timeout: 0.1
    max_retries: 2
    # Speed words of negative demands (MotorCommand volts -> CV word): ones_complement
    # (serial_cstm's ~int_val) or twos_complement.
    negative_encoding: ones_complement
    # Speed demand input: serial (initiate + manual, CV frames) or analog (initiate +
    # automatic; the +-10 V line carries the demand).
    speed_input: serial
    # Send disconnect.txt after stop.txt at cleanup, shutdown and exit.
    disconnect_at_cleanup: true
    # Rate of /eha/amplifier/status [Hz].
    status_rate: 10.0
    # Configure and activate at start-up.
    autostart: true
