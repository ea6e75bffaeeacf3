"""What every bacal node shares: signal-safe main loop, spec-table parameters, QoS, topics."""
