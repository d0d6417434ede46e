"""Experiments over the method: evaluations, trials and the parameter studies (DESIGN §11)."""
