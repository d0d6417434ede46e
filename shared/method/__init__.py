"""The navigation method, what a real robot runs: geometry and the camera model, PGHs and
recognition (paper §3.2), local and global navigation (§3.3), teaching a map (§3.1), the
topological map and A*, relocalisation and recovery. It reaches the robot only through
:mod:`shared.method.ports`; the simulator (`shared.sim`) is one implementation of them."""
