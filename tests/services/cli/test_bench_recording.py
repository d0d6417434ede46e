"""`python -m services.cli.bench.recording` runs: its command line builds the corridor map
and measures the step-report hook (the launched system's missions, minutes long, are stood in
for: they are the benchmark's, not this test's)."""

from __future__ import annotations

import json
import sys

from services.cli.bench import recording


def test_the_recording_benchmark_measures_the_step_hook(monkeypatch, tmp_path) -> None:
    arms: list[tuple] = []

    def system_arms(map_path, pairs, workers, rec_dir) -> dict:
        arms.append((map_path.is_file(), pairs, workers))
        return {"ratio_with_vs_without": 1.0}

    monkeypatch.setattr(recording, "system_arms", system_arms)
    out_path = tmp_path / "rec.json"
    monkeypatch.setattr(sys, "argv", ["recording", "--hook-steps", "3", "--pairs", "1",
                                      "--json", str(out_path)])
    recording.main()
    out = json.loads(out_path.read_text())
    hook = out["step_hook_us"]
    assert hook["no_subscriber"] > 0 and hook["subscriber"] > 0
    assert hook["scene_lines"] > 0
    assert arms == [(True, 1, 2)]  # the map it built, handed on to the system's missions
    assert out["ratio_with_vs_without"] == 1.0
