"""A small measurement study of the PGH parameters (bins, d_max, blur) on indoor-like views.

For each setting and draw: a 220-line indoor-like view is the model; the scene is the same view
with Gaussian endpoint noise (0.5 px per coordinate, and 1.0 px), or an unrelated view drawn
the same way. The score is the recognition's: the mean over model lines of the best
Bhattacharyya coefficient over the scene lines. Also reported: how often the best scene line is
the true one (labelling accuracy), and the self-score of a view whose collinear line pairs are
jittered by 1e-9 px only — the float-jitter trap of a distance-bin edge at d = 0 (even D).

Run: ``.venv/bin/python -m tests.support.pgh_study`` (prints a table); the slow test in
``tests/method/test_pgh.py`` asserts the headline separation.
"""

from __future__ import annotations

import math

import numpy as np

from services.cli.bench.pgh import indoor_like_lines
from shared.method.pgh import bhattacharyya_from_sqrt, pairwise_histograms, sqrt_histograms
from shared.method.recognition.model_database import PGHParams

Setting = PGHParams  #: a setting of the study is the recognition's PGH settings


def label(setting: PGHParams) -> str:
    b = "" if setting.blur is None else f" blur{setting.blur}"
    return f"{setting.angle_bins}x{setting.dist_bins} d{setting.d_max_px:.0f}{b}"


SETTINGS = (
    Setting(),
    Setting(dist_bins=33),
    Setting(8, 16),
    Setting(32, 64),
    Setting(16, 32, 100.0),
    Setting(16, 32, 250.0),
    Setting(blur=(0.5, 0.5)),
    Setting(blur=(1.0, 1.0)),
)


def with_collinear_partners(lines: np.ndarray, rng: np.random.Generator, share: float = 0.3):
    """Add, for a share of lines, a collinear piece continuing it after a 5-20 px gap."""
    pick = rng.random(len(lines)) < share
    out = [lines]
    for x1, y1, x2, y2 in lines[pick]:
        d = np.array([x2 - x1, y2 - y1])
        length = float(np.hypot(*d))
        d /= length
        start = np.array([x2, y2]) + rng.uniform(5, 20) * d
        end = start + rng.uniform(10, 60) * d
        out.append(np.array([[start[0], start[1], end[0], end[1]]]))
    return np.vstack(out)


def _scores(s_model: np.ndarray, s_scene: np.ndarray) -> tuple[float, np.ndarray]:
    b = bhattacharyya_from_sqrt(s_scene, s_model)  # (scene, model)
    return float(b.max(axis=0).mean()), b.argmax(axis=0)


def run_study(
    settings=SETTINGS, *, n_lines: int = 220, draws: int = 8, seed: int = 0
) -> list[dict[str, float | str]]:
    """One row of figures per setting (means and standard deviations over the draws)."""
    rows = []
    for setting in settings:
        rng = np.random.default_rng(seed)  # the same views for every setting

        def sq(lines, setting=setting):
            return sqrt_histograms(
                pairwise_histograms(
                    lines,
                    angle_bins=setting.angle_bins,
                    dist_bins=setting.dist_bins,
                    d_max_px=setting.d_max_px,
                    blur=setting.blur,
                )
            )

        figs: dict[str, list[float]] = {k: [] for k in ("n05", "n10", "unrel", "acc05", "jit")}
        for _ in range(draws):
            model = indoor_like_lines(n_lines, rng)
            s_model = sq(model)
            for key, sigma in (("n05", 0.5), ("n10", 1.0)):
                score, best = _scores(s_model, sq(model + rng.normal(0, sigma, model.shape)))
                figs[key].append(score)
                if key == "n05":
                    figs["acc05"].append(float((best == np.arange(n_lines)).mean()))
            figs["unrel"].append(_scores(s_model, sq(indoor_like_lines(n_lines, rng)))[0])
            collinear = with_collinear_partners(model, rng)
            jitter = collinear + rng.normal(0, 1e-9, collinear.shape)
            figs["jit"].append(_scores(sq(collinear), sq(jitter))[0])
        row: dict[str, float | str] = {"setting": label(setting)}
        for k, v in figs.items():
            row[k] = float(np.mean(v))
            row[k + "_std"] = float(np.std(v))
        row["separation"] = (row["n05"] - row["unrel"]) / math.sqrt(
            0.5 * (row["n05_std"] ** 2 + row["unrel_std"] ** 2)
        )
        rows.append(row)
    return rows


def format_table(rows: list[dict[str, float | str]]) -> str:
    head = (
        f"{'setting':<24}{'self 0.5px':>16}{'self 1.0px':>16}{'unrelated':>16}"
        f"{'sep':>7}{'label acc':>10}{'jitter self':>12}"
    )
    lines = [head]
    for r in rows:
        lines.append(
            f"{r['setting']:<24}"
            f"{r['n05']:>9.4f}±{r['n05_std']:.4f}{r['n10']:>9.4f}±{r['n10_std']:.4f}"
            f"{r['unrel']:>9.4f}±{r['unrel_std']:.4f}{r['separation']:>7.1f}"
            f"{r['acc05']:>10.3f}{r['jit']:>12.4f}"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    print(format_table(run_study()))
