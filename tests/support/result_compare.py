"""Comparing two recognition results that came by different code paths.

A narrow scale search, a batch of views and a job run in a worker all do the method's float32
matrix products in other shapes than the full one-by-one search. BLAS kernels promise nothing
about the order they sum in, and it differs between CPU families (AVX2 and AVX-512 kernels,
`OPENBLAS_CORETYPE`), so the same result can differ in its last float32 bits. What the method
promises is the same answer: the same labels, counts and decisions exactly, and the same scores,
positions and scales to float32 accuracy. That is what these compare.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: float32 carries ~7 significant digits (eps 1.2e-7); sums of a few hundred products in
#: another order move the last digit or two. 1e-5 relative is ~100 ulps, far below any
#: difference the method acts on (its thresholds are ~1e-2).
RTOL = 1e-5
#: for values near zero (a residual, a margin): 1e-6 in the quantity's own unit (px, rad, m/s)
ATOL = 1e-6


def assert_close(a: Any, b: Any, name: str = "") -> None:
    """Equal exactly where exactness is the method's (ints, bools, labels, strings), within
    float32 accuracy where a value is a float (NaN equals NaN)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        assert a.shape == b.shape, f"{name}: shape {a.shape} != {b.shape}"
        if np.issubdtype(a.dtype, np.floating) or np.issubdtype(b.dtype, np.floating):
            np.testing.assert_allclose(a, b, rtol=RTOL, atol=ATOL, equal_nan=True, err_msg=name)
        else:
            np.testing.assert_array_equal(a, b, err_msg=name)
    elif isinstance(a, float) or isinstance(b, float):
        assert (np.isnan(a) and np.isnan(b)) or abs(a - b) <= ATOL + RTOL * abs(b), (
            f"{name}: {a!r} != {b!r} within rtol={RTOL}, atol={ATOL}")
    else:
        assert a == b, f"{name}: {a!r} != {b!r}"


def assert_same_result(a: Any, b: Any, skip: tuple[str, ...] = ()) -> None:
    """Two RecognitionResults (anything with `as_dict()`) the same, field for field."""
    for name, value in a.as_dict().items():
        if name not in skip:
            assert_close(value, getattr(b, name), name)
