"""Benchmark code, beside the command that runs it: `stereonav bench` (:mod:`.run`: PGH
(:mod:`.pgh`), render (:mod:`.render`) and recognition figures side by side) and the worker
pool's throughput (``python -m services.cli.bench.bus``). Benchmarks are not library code.

The controller's own benchmark stays with the controller: ``python -m services.cli.bench.controller``.
"""


def emit(figures: dict, json_path=None) -> None:
    """Print a benchmark's figures as JSON, and write them to `json_path` when given."""
    import json

    text = json.dumps(figures, indent=2)
    print(text)
    if json_path:
        json_path.write_text(text)
