"""The simulated stereo head's benchmark reports every peer side by side (no timing is
asserted: speed is for BENCHMARKS.md)."""

from __future__ import annotations

import pytest

from services.cli.bench.stereo_render import main, run


def test_stereo_render_benchmark_reports_fast_reference_and_lines():
    figures = run(views=3, world_seed=0)
    for peer in ("images_fast_pair", "images_fast_crowded_pair", "images_reference_pair",
                 "lines_scene_plus_model"):
        assert 0 < figures[peer]["median_ms"] <= figures[peer]["p90_ms"]
    assert figures["reference_over_fast"] > 0
    assert figures["image_px"] == [640, 480]


def test_stereo_render_benchmark_refuses_a_held_out_world():
    with pytest.raises(SystemExit):
        main(["--world-seed", "205"])
