"""The simulator the method is evaluated in (DESIGN §3, §7): the generated wire-frame world,
rendering, the eight perturbation sources, people and robots, the magnetic field, the
simulated stereo head, base and robot (implementations of `shared.method.ports`), the
simulation profiles, and exploring a simulated world into its default map."""
