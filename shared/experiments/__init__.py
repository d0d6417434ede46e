"""Experiments on the simulator: Table 1's evaluation (`table1`) and the kidnapped-robot
trials (`kidnapped`), each judged on the simulator's ground truth."""
