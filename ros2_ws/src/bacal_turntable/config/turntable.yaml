# Parameters of bacal_turntable/turntable_driver (every one is read-only: set it before start).
turntable_driver:
  ros__parameters:
    # Serial port of the table controller: a device path (/dev/ttyUSB0, a pty) or a pyserial
    # URL (socket://host:port). Required; the stand's value goes here or on the command line.
    port: /dev/ttyUSB0
    # Baud rate of the serial line, bit/s (50..4000000; ignored by socket:// URLs).
    baud_rate: 115200
    # Dialect of the table controller (bacal_turntable.codec.KNOWN_DIALECTS); bacal-scpi/1 is
    # the documented default (DESIGN.md 4.1).
    protocol: bacal-scpi/1
    # MEAS? polls per second of the node clock (simulated seconds under use_sim_time), 0.1..1000.
    poll_rate_hz: 20.0
    # Read/write timeout of one request/reply transaction, s of wall time (0.001..10).
    timeout_s: 0.2
    # First delay before reopening a port that could not be opened or dropped, s of wall time;
    # doubles per failed attempt (0.01..60).
    reconnect_min_s: 0.5
    # Cap of that doubling delay, s of wall time (at least reconnect_min_s; ..600).
    reconnect_max_s: 10.0
    # Consecutive failed polls (timeout, malformed or error reply) that drop and reopen the link;
    # a port error (device vanished) drops it at once. 1..100.
    max_failures: 3
    # Accept targets on /bacal/turntable/target. Moves are sent only when the table reports
    # itself motorised and in remote mode (STAT? bits 1 and 3); others are counted as rejected.
    allow_move: true
    # Period of the /diagnostics status (link state, counters, identity), s of wall time
    # (0.05..60).
    diagnostics_period_s: 1.0
    # Configure and activate at start without a lifecycle manager (tests, ./bacal demo).
    # false: the node waits in 'unconfigured' for /turntable_driver/change_state (the launch
    # file drives the transitions itself).
    autostart: false
