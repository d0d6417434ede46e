"""Experiments run against the simulator's truth: evaluations, trials and map checks."""
