"""Validation of the method: seeded Monte Carlo over random truths."""
