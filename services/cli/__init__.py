"""The `stereonav` command line (:mod:`services.cli.main`) and what its commands run.

``launcher`` starts the services as processes (`stereonav up`, the demo), ``supervisor``
restarting any that exits; ``demo`` drives a
mission through the gateway; maps are built, cached and loaded by :mod:`shared.sim.mapbuild`
(`stereonav map build`, the planner service and the evaluation share it); ``evaluate`` and ``figures`` are `stereonav eval`;
``bench`` holds the benchmark code (`stereonav bench`, ``python -m services.cli.bench.bus``).
"""
