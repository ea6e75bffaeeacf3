"""Accelerometer-block driver: frame protocol, window averaging, lifecycle node."""
