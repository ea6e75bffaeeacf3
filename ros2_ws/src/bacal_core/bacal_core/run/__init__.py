"""Dwells, plans, the run state machine, the stand parameter file and the run records."""
