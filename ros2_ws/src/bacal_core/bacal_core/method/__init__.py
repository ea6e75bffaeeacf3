"""Step (a) filter, two-step solver, single-step cross-check and diagnostics."""
