"""Restricted-range two-face calibration method, estimator and recorder nodes, replay."""
