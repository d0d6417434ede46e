"""`python -m services.cli.bench.capture` runs its four captures through the real services
(slow: it renders pairs)."""

from __future__ import annotations

import pytest

from services.cli.bench.capture import bench


@pytest.mark.slow
def test_the_capture_bench_measures_each_mode(world0) -> None:
    out = bench(world0, 1)
    for mode in ("lines", "images_simulated", "images_bus", "images_model"):
        assert out[mode]["median_ms"] > 0, mode
    assert 2 * 640 * 480 < out["frame_bytes"] < 2 * 640 * 480 + 1024  # raw pixels, no more
    # a model rides with the scene: its reply is larger than the scene's alone
    assert out["images_model"]["reply_bytes"] > out["images_bus"]["reply_bytes"] + 1000
