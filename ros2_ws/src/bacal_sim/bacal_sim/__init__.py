"""Virtual calibration stand: truth physics and device emulators on pseudo-terminals."""
