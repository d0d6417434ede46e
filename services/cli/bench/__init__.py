"""Benchmark code, beside the command that runs it: `stereonav bench` (:mod:`.run`: PGH
(:mod:`.pgh`), render (:mod:`.render`) and recognition figures side by side) and the worker
pool's throughput (``python -m services.cli.bench.bus``), one control step over the bus
against in process (``python -m services.cli.bench.controller``; it was the controller's own,
and pulled the simulator into the controller). Benchmarks are not library code.
"""


def emit(figures: dict, json_path=None) -> None:
    """Print a benchmark's figures as JSON, and write them to `json_path` when given."""
    import json

    text = json.dumps(figures, indent=2)
    print(text)
    if json_path:
        json_path.write_text(text)
