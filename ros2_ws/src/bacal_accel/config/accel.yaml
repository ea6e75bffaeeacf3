# Parameters of bacal_accel/accel_driver (all read-only: change them with cleanup + configure).
accel_driver:
  ros__parameters:
    port: /dev/ttyUSB1             # serial port or pyserial URL (socket://host:port, a pty path)
    baud_rate: 921600              # bit/s; 1 kHz frames need >= 250000 (25 bytes x 10 bits)
    protocol: bacal-frame/1        # dialect of the block (bacal_accel.codec.KNOWN_DIALECTS)
    sample_rate_hz: 100.0          # device frame rate in device time, Hz (window length in frames)
    window_s: 1.0                  # averaging window, s of device time: window_s * sample_rate_hz frames
    scale_mps2_per_lsb: 1.0e-7     # nominal scale of the channel outputs, m/s^2 per LSB
    frame_id: accel_block          # header.frame_id of the published messages (block frame); in a run the stand file's '/**' frame_id, the estimator's too, overrides it
    covariance_method: batch_means # covariance of the window mean: batch_means or white
    n_batches: 10                  # batches per window for batch_means (2 .. frames per window)
    reject_status_mask: 143        # status bits that drop a window: 0x8F = over-range x/y/z,
                                   # temperature not settled, self-test fault
    publish_raw: false             # also publish every frame on /bacal/accel/raw
    reconnect_min_s: 0.2           # first delay before reopening the port, s (wall time), doubling
    reconnect_max_s: 5.0           # cap of that doubling delay, s (wall time, >= reconnect_min_s)
    silence_timeout_s: 1.0         # no byte this long on an open port: the block is silent (ERROR), s (wall)
    clock_tolerance_ppm: 200.0     # bound of the device tick's rate error, ppm (stamps from the tick)
    diagnostics_period_s: 1.0      # period of /diagnostics, s (wall time)
    autostart: false               # true: configure and activate at start, no lifecycle manager
