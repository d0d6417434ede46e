"""The disparity matched at the samples along segments (issue #24: the front end's cost): the
vectorised match against a plain-Python oracle, a known shift recovered from a prior that is
off, and the motorcycle pair's goals with SGBM at half size as the prior."""

from __future__ import annotations

import numpy as np
import pytest

from shared.method.stereo import (
    DisparityParams,
    FrontEndParams,
    SegmentMatchParams,
    match_at_points,
    stereo_edges,
)
from tests.method.stereo_pairs import endpoint_errors, motorcycle_grey
from tests.method.test_stereo_frontend import MOTORCYCLE


def _match_reference(left, right, x, y, prior, p: SegmentMatchParams) -> float:
    """One point, plain Python: SAD over the window for each candidate, equiangular refinement."""
    h, r = p.half_window_px, p.radius_px
    if not np.isfinite(prior):
        return float("nan")
    d0 = int(round(prior))
    xi, yi = int(round(x)), int(round(y))
    rows, cols = left.shape
    if not (h <= yi < rows - h and h <= xi < cols - h and xi - d0 - r - h >= 0
            and xi - d0 + r + h < cols):
        return float("nan")
    costs = []
    for d in range(d0 - r, d0 + r + 1):
        total = 0
        for dy in range(-h, h + 1):
            for dx in range(-h, h + 1):
                total += abs(int(left[yi + dy, xi + dx]) - int(right[yi + dy, xi + dx - d]))
        costs.append(float(total))
    best = min(range(len(costs)), key=lambda i: (costs[i], i))
    if best in (0, len(costs) - 1) or min(costs) >= (1 - p.min_contrast) * max(costs):
        return float("nan")
    c_m, c_0, c_p = costs[best - 1], costs[best], costs[best + 1]
    rise = max(c_m, c_p) - c_0
    shift = 0.5 * (c_m - c_p) / rise if rise > 0 else 0.0
    return d0 - r + best + max(-0.5, min(0.5, shift))


@pytest.fixture(scope="module")
def textured_pair():
    """A random texture, and the same shifted 12.3 px left (the right image): disparity
    12.3 px everywhere (linear interpolation between columns)."""
    rng = np.random.default_rng(3)
    base = rng.uniform(0, 255, (60, 400))
    base = (base + np.roll(base, 1, axis=1) + np.roll(base, 1, axis=0)) / 3.0  # some spread
    cols = np.arange(400)
    right = np.stack([np.interp(cols + 12.3, cols, row) for row in base])
    return base.astype(np.uint8)[:, :380], right.astype(np.uint8)[:, :380]


def test_vectorised_match_is_the_plain_oracle(textured_pair):
    left, right = textured_pair
    rng = np.random.default_rng(1)
    points = np.column_stack([rng.uniform(0, 380, 300), rng.uniform(0, 60, 300)])
    prior = 12.3 + rng.uniform(-2.5, 2.5, 300)
    prior[::17] = np.nan
    params = SegmentMatchParams()
    fast = match_at_points(left, right, points, prior, params)
    slow = np.array([_match_reference(left, right, x, y, d, params)
                     for (x, y), d in zip(points, prior, strict=True)])
    assert np.array_equal(np.isnan(fast), np.isnan(slow))
    assert np.isfinite(fast).sum() > 200
    np.testing.assert_allclose(fast[np.isfinite(fast)], slow[np.isfinite(slow)], atol=1e-9)


def test_a_known_disparity_comes_back_from_a_prior_that_is_off(textured_pair):
    left, right = textured_pair
    points = np.column_stack([np.linspace(40, 360, 50), np.full(50, 30.0)])
    found = match_at_points(left, right, points, np.full(50, 14.4))  # 2.1 px off
    assert np.isfinite(found).mean() > 0.9
    assert np.nanmedian(np.abs(found - 12.3)) < 0.15
    # a prior just beyond the search radius finds the best at its edge: left out, not taken
    beyond = match_at_points(left, right, points, np.full(50, 16.3))
    assert np.isnan(beyond).mean() > 0.8


def test_motorcycle_pair_with_the_match_at_the_samples():
    """SGBM at half size as the prior, matched again at full size at the samples: the goals
    (>= 80 % of the segments longer than 20 px lifted, median endpoint disparity error <=
    0.5 px) held (measured 81 % and 0.23 px, against 86 % and 0.41 px for the prior alone)."""
    left, right, truth = motorcycle_grey()
    params = FrontEndParams(disparity=DisparityParams(pyramid_levels=1),
                            match=SegmentMatchParams())
    edges = stereo_edges(left, right, MOTORCYCLE, params)
    long, err = endpoint_errors(edges.lines_px, edges.disparity_px, truth)
    assert np.count_nonzero(long & edges.lifted) >= 0.8 * long.sum()
    assert np.median(err) <= 0.3


def test_bad_match_settings_get_a_clear_error():
    with pytest.raises(ValueError, match="radius_px must be 1-16"):
        SegmentMatchParams(radius_px=0)
    with pytest.raises(ValueError, match="half_window_px must be 1-5"):
        SegmentMatchParams(half_window_px=9)
