"""Experiments over the method: evaluations, trials and the parameter studies (docs/tuning.md)."""
