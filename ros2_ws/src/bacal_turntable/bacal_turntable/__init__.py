"""Rotary-table driver: SCPI-style protocol codec and lifecycle node."""
