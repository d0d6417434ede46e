"""The simulator: the world, its rendering and perturbation, the simulated head, base and robot."""
