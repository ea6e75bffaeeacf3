"""Text files: the calibration file, the simulator truth, shared YAML helpers."""
