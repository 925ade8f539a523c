# Default parameters of the encoder node (eha_encoder/encoder_node.py), thesis sections 3.1-3.2.
# All are read-only: they are fixed when the node starts.
encoder:
  ros__parameters:
    backend: isc3n            # isc3n: the card through port_device; sim: /eha/sim/encoder_count
    port_device: /dev/port    # I/O port device of backend isc3n (needs CAP_SYS_RAWIO)
    base_address: 768         # I/O base address of the card, 0x300 (BASE_ADDRESS)
    channel: 0                # connector 0, 1 or 2 the encoder is attached to (CHANNEL)
    mode: 0                   # 0 continuous count, 1 reference initialisation (MODE)
    preset_counts: 0          # counter value loaded at start [counts] (PRESET); sim: unused
    metres_per_count: 5.0e-8  # 50 nm linear scale (1/CONV_FACTOR) [m]
    sample_rate: 1000.0       # reads and readings per second [Hz], the thesis's 1 kHz loop
    stale_timeout: 0.005      # age of the newest simulator count beyond which it is stale [s]
    diagnostics_period: 1.0   # period of the status on /diagnostics [s]
    # max_plausible_speed [m/s] defaults to 2 x the rod speed at full pump flow
    # (4000 rpm x D_p / A, 0.140 m/s); a faster change of position is reported, not published.
