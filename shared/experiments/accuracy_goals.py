"""The accuracy goals a setting is validated against, and the side-by-side comparison.

The bounds are README's figures for `paper`, as `tests/experiments/test_accuracy.py` asserts them: every
target reached, mean |ΔX|, |ΔY| ≤ 3 cm and |Δθ| ≤ 0.3° over the approached nodes, and a p95
within three times its mean. A tuned setting is recommended as the default only if it is no
worse than the defaults on every one of them, on worlds the study never saw (docs/tuning.md).
"""

from __future__ import annotations

import math

#: mean over the approached nodes: |ΔX| cm, |ΔY| cm, |Δθ| °
MEAN_BOUNDS: dict[str, float] = {"dx_cm": 3.0, "dy_cm": 3.0, "dtheta_deg": 0.3}
#: the tail: p95 at most this many times the mean
P95_OVER_MEAN = 3.0
#: the fraction of experiments whose target is reached
REACHED_RATE = 1.0


def _finite(v: float) -> bool:
    return isinstance(v, int | float) and math.isfinite(v)


def compare(chosen: dict, defaults: dict) -> list[dict]:
    """One row per goal for two `shared.experiments.table1.summary` dicts: the goal, both values,
    whether each meets it, and whether the chosen one is no worse than the defaults."""
    rows = [{"goal": f"reached_rate >= {REACHED_RATE}", "chosen": chosen["reached_rate"],
             "defaults": defaults["reached_rate"],
             "chosen_meets": chosen["reached_rate"] >= REACHED_RATE,
             "defaults_meets": defaults["reached_rate"] >= REACHED_RATE,
             "no_worse": chosen["reached_rate"] >= defaults["reached_rate"]}]
    for key, bound in MEAN_BOUNDS.items():
        for stat, limit_of in (("mean", lambda s, b=bound: b),
                               ("p95", lambda s, k=key: P95_OVER_MEAN * s[k]["mean"])):
            c, d = chosen[key][stat], defaults[key][stat]
            goal = (f"{key} mean <= {bound}" if stat == "mean"
                    else f"{key} p95 <= {P95_OVER_MEAN} x its mean")
            rows.append({
                "goal": goal, "chosen": c, "defaults": d,
                "chosen_meets": _finite(c) and c <= limit_of(chosen),
                "defaults_meets": _finite(d) and d <= limit_of(defaults),
                # lower is better; a chosen setting with no approached node is worse
                "no_worse": _finite(c) and (not _finite(d) or c <= d),
            })
    return rows


def recommended(rows: list[dict]) -> bool:
    """The chosen setting may become the default: no worse on every goal."""
    return all(r["no_worse"] for r in rows)
