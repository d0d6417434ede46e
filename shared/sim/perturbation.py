"""The eight perturbation sources of the wire-frame simulation (DESIGN §3, paper §4).

Sources, with their stable short names (`SOURCES`):

====  =========================  ================================================================
 #    name                       model (the "paper" profile)
====  =========================  ================================================================
 1    image_noise                every 2D endpoint coordinate + N(0, 0.5 px)
 2    lateral_shift              whole 2D segment moved along its unit normal by N(0, 0.5 px)
 3    edge_loss                  a segment is lost with p 0.10, or (p 0.20) fragmented into 2-3
                                 pieces separated by gaps drawn uniformly in [2, 6] px
 4    geometric_approximation    each endpoint moved along its segment by N(0, 1.5 px); a segment
                                 over 100 px is split at its midpoint, the joint displaced 1 px
                                 off the line (side drawn at random)
 5    corner_loss                with p 0.15 an endpoint retracts along the segment by U[3, 10] px
 6    corner_match               stereo endpoint correspondence error along the epipolar line,
                                 N(0, 0.3 px) on the right endpoint's x, i.e. on the disparity
 7    stereo_match               disparity + N(0, 0.2 px); 2 % of disparities are instead gross
                                 mismatches of +-U[2, 8] px
 8    calibration                the true rig: baseline +1 %, focal -0.5 %, principal point
                                 (+1.5, -1.0) px, 0.1 deg rotation about each rig axis
====  =========================  ================================================================

Sources 1-5 act on each 2D view (:func:`perturb_lines`), 6-7 on the stereo disparities of the
endpoints (:func:`perturb_disparity`), 8 on the rig that forms the images (:func:`true_rig`);
the robot triangulates and reprojects with the nominal rig.

Profiles (:func:`profile`): ``none`` (every magnitude and probability zero), ``paper`` (the
table, the default) and ``double`` (``paper.scaled(2)``). Scaling multiplies every sigma, every
probability (each capped at 1; the fragmentation probability is further capped at
``1 - loss_p`` because loss and fragmentation are exclusive outcomes of one draw), both ends of
every magnitude range (gaps 4-12 px, corner retraction 6-20 px, gross mismatches 4-16 px), the
1 px split-joint offset (2 px) and every calibration error (baseline +2 %, focal -1 %, principal
point (+3, -2) px, 0.2 deg). Counts and thresholds are not magnitudes and stay: 2-3 fragments,
the 100 px split length.

Every source can be switched off (`PerturbationProfile.only`, `.without`). A source that is off
or whose magnitudes are all zero draws nothing from the rng, so the ``none`` profile returns the
input values and leaves the generator's state untouched.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field, fields, replace

import numpy as np

from shared.method.camera import StereoRig
from shared.method.geometry import rotation_xyz

#: Stable short names of the eight sources, in the paper's order.
SOURCES: tuple[str, ...] = (
    "image_noise",
    "lateral_shift",
    "edge_loss",
    "geometric_approximation",
    "corner_loss",
    "corner_match",
    "stereo_match",
    "calibration",
)

#: Names accepted by :func:`profile`.
PROFILE_NAMES: tuple[str, ...] = ("none", "paper", "double")


@dataclass(frozen=True)
class PerturbationProfile:
    """Every magnitude and probability of DESIGN §3's table. Defaults are the "paper" profile."""

    name: str = "paper"
    # 1 image noise
    image_noise_sigma_px: float = 0.5  #: per endpoint coordinate [px]
    # 2 lateral edge shifting
    lateral_shift_sigma_px: float = 0.5  #: whole segment along its normal [px]
    # 3 edge detection loss
    loss_p: float = 0.10  #: probability a segment is lost
    fragment_p: float = 0.20  #: probability a segment is fragmented (exclusive with loss)
    fragment_pieces: tuple[int, int] = (2, 3)  #: inclusive range of the number of pieces
    fragment_gap_px: tuple[float, float] = (2.0, 6.0)  #: uniform range of each gap [px]
    # 4 geometric approximation error
    approximation_sigma_px: float = 1.5  #: endpoint movement along the segment [px]
    split_length_px: float = 100.0  #: segments longer than this are split in two [px]
    split_offset_px: float = 1.0  #: displacement of the joint off the line [px]
    # 5 corner detection loss
    corner_loss_p: float = 0.15  #: probability, per endpoint, of a retraction
    corner_retract_px: tuple[float, float] = (3.0, 10.0)  #: uniform range of the retraction [px]
    # 6 corner match error
    corner_match_sigma_px: float = 0.3  #: along the epipolar line [px]
    # 7 stereo match error
    stereo_match_sigma_px: float = 0.2  #: disparity noise [px]
    gross_mismatch_p: float = 0.02  #: probability of a gross mismatch per disparity
    gross_mismatch_px: tuple[float, float] = (2.0, 8.0)  #: uniform range of its magnitude [px]
    # 8 camera calibration error (the true rig relative to the nominal one)
    baseline_error_frac: float = 0.01
    focal_error_frac: float = -0.005
    principal_point_error_px: tuple[float, float] = (1.5, -1.0)
    rotation_error_rad: tuple[float, float, float] = (math.radians(0.1),) * 3  #: about x, y, z
    #: the sources that are switched on (names from `SOURCES`)
    enabled: frozenset[str] = field(default_factory=lambda: frozenset(SOURCES))

    def __post_init__(self) -> None:
        object.__setattr__(self, "enabled", frozenset(self.enabled))
        _check_sources(self.enabled)
        for name in ("loss_p", "fragment_p", "corner_loss_p", "gross_mismatch_p"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {p}")
        if self.loss_p + self.fragment_p > 1.0 + 1e-12:
            raise ValueError("loss_p + fragment_p must not exceed 1 (exclusive outcomes)")
        for name in (
            "image_noise_sigma_px", "lateral_shift_sigma_px", "approximation_sigma_px",
            "split_offset_px", "corner_match_sigma_px", "stereo_match_sigma_px",
        ):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("fragment_gap_px", "corner_retract_px", "gross_mismatch_px"):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo <= hi:
                raise ValueError(f"{name} must satisfy 0 <= low <= high, got {(lo, hi)}")
        lo_k, hi_k = self.fragment_pieces
        if not 2 <= lo_k <= hi_k:
            raise ValueError(f"fragment_pieces must satisfy 2 <= low <= high, got {(lo_k, hi_k)}")
        if self.split_length_px <= 0.0:
            raise ValueError("split_length_px must be > 0")

    # -- switches ---------------------------------------------------------------------------

    def only(self, *sources: str) -> PerturbationProfile:
        """This profile with only the named sources switched on (name gains ``[only=...]``)."""
        _check_sources(sources)
        return replace(
            self, name=f"{self.name}[only={','.join(sources)}]", enabled=frozenset(sources)
        )

    def without(self, *sources: str) -> PerturbationProfile:
        """This profile with the named sources switched off (name gains ``[without=...]``)."""
        _check_sources(sources)
        return replace(
            self,
            name=f"{self.name}[without={','.join(sources)}]",
            enabled=self.enabled - frozenset(sources),
        )

    def is_active(self, source: str) -> bool:
        """True when `source` is switched on and would change something."""
        _check_sources((source,))
        if source not in self.enabled:
            return False
        return {
            "image_noise": self.image_noise_sigma_px > 0.0,
            "lateral_shift": self.lateral_shift_sigma_px > 0.0,
            "edge_loss": self.loss_p > 0.0 or self.fragment_p > 0.0,
            "geometric_approximation": self.approximation_sigma_px > 0.0
            or self.split_offset_px > 0.0,
            "corner_loss": self.corner_loss_p > 0.0 and self.corner_retract_px[1] > 0.0,
            "corner_match": self.corner_match_sigma_px > 0.0,
            "stereo_match": self.stereo_match_sigma_px > 0.0 or self.gross_mismatch_p > 0.0,
            "calibration": self.baseline_error_frac != 0.0
            or self.focal_error_frac != 0.0
            or any(v != 0.0 for v in self.principal_point_error_px)
            or any(v != 0.0 for v in self.rotation_error_rad),
        }[source]

    @property
    def active_sources(self) -> tuple[str, ...]:
        return tuple(s for s in SOURCES if self.is_active(s))

    # -- scaling ----------------------------------------------------------------------------

    def scaled(self, factor: float, name: str | None = None) -> PerturbationProfile:
        """Every magnitude and probability times `factor` (see the module docstring)."""
        if factor < 0.0:
            raise ValueError(f"factor must be >= 0, got {factor}")
        changes: dict[str, object] = {"name": name or f"{self.name}x{factor:g}"}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name.endswith("_sigma_px") or f.name in (
                "split_offset_px", "baseline_error_frac", "focal_error_frac",
            ):
                changes[f.name] = v * factor
            elif f.name in ("fragment_gap_px", "corner_retract_px", "gross_mismatch_px",
                            "principal_point_error_px", "rotation_error_rad"):
                changes[f.name] = tuple(x * factor for x in v)
        loss = min(1.0, self.loss_p * factor)
        changes["loss_p"] = loss
        changes["fragment_p"] = min(1.0 - loss, self.fragment_p * factor)
        changes["corner_loss_p"] = min(1.0, self.corner_loss_p * factor)
        changes["gross_mismatch_p"] = min(1.0, self.gross_mismatch_p * factor)
        return replace(self, **changes)  # type: ignore[arg-type]


def _check_sources(sources: Iterable[str]) -> None:
    unknown = sorted(set(sources) - set(SOURCES))
    if unknown:
        raise ValueError(f"unknown perturbation source(s) {unknown}; valid: {list(SOURCES)}")


def profile(name: str = "paper") -> PerturbationProfile:
    """The named profile: "none", "paper" (default) or "double"."""
    paper = PerturbationProfile()
    if name == "paper":
        return paper
    if name == "none":
        return paper.scaled(0.0, name="none")
    if name == "double":
        return paper.scaled(2.0, name="double")
    raise ValueError(f"unknown perturbation profile {name!r}; valid: {list(PROFILE_NAMES)}")


# -- sources 1-5: one 2D view -----------------------------------------------------------------


@dataclass(frozen=True)
class PerturbedLines:
    """The perturbed 2D segments of one view.

    lines_px: (M, 4) x1, y1, x2, y2 [px]; each piece keeps its source line's direction.
    source_index: (M,) int64, the input line each piece came from (ascending).
    source_t: (M, 2) each output endpoint projected onto its (unperturbed) source line, as a
        fraction from the source's first endpoint (0) to its second (1). Not clipped: noise can
        put an endpoint slightly beyond [0, 1]. A zero-length source line gives (0, 1).
    """

    lines_px: np.ndarray
    source_index: np.ndarray
    source_t: np.ndarray


def perturb_lines(
    lines_px: np.ndarray, profile: PerturbationProfile, rng: np.random.Generator
) -> PerturbedLines:
    """Apply sources 1-5 to the (N, 4) segments [px] of one 2D view.

    Order (each step acts on the pieces the previous one produced):
      1. edge detection loss / fragmentation (3) — the detector sees or misses the edge;
      2. geometric approximation (4) — the polygoniser places the endpoints and splits long
         segments (split decided on the length after the endpoint movement);
      3. corner detection loss (5) — a piece whose two retractions reach its length is dropped;
      4. lateral edge shifting (2) — per piece;
      5. image noise (1) last, per endpoint coordinate.
    Pieces can be short; dropping those under the rig's minimum length is the caller's job.
    """
    lines = np.asarray(lines_px, dtype=np.float64)
    if lines.ndim != 2 or lines.shape[1] != 4:
        raise ValueError(f"lines_px must have shape (N, 4), got {lines.shape}")
    a, b = lines[:, :2].copy(), lines[:, 2:].copy()
    src = np.arange(len(lines), dtype=np.int64)

    # step 1: edge detection loss and fragmentation
    if profile.is_active("edge_loss"):
        a, b, src = _edge_loss(a, b, src, profile, rng)
    # step 2: geometric approximation error
    if profile.is_active("geometric_approximation"):
        a, b, src = _geometric_approximation(a, b, src, profile, rng)
    # step 3: corner detection loss
    if profile.is_active("corner_loss"):
        a, b, src = _corner_loss(a, b, src, profile, rng)
    # step 4: lateral edge shifting
    if profile.is_active("lateral_shift"):
        u, _ = _direction(a, b)
        normal = np.stack([-u[:, 1], u[:, 0]], axis=1)
        shift = normal * rng.normal(0.0, profile.lateral_shift_sigma_px, (len(a), 1))
        a, b = a + shift, b + shift
    # step 5: image noise
    if profile.is_active("image_noise"):
        sigma = profile.image_noise_sigma_px
        a = a + rng.normal(0.0, sigma, a.shape)
        b = b + rng.normal(0.0, sigma, b.shape)

    out = np.concatenate([a, b], axis=1).reshape(-1, 4)
    return PerturbedLines(out, src, _source_t(lines, out, src))


@dataclass(frozen=True)
class DetectorNoise:
    """Sources 1–5 of `profile` as the method's `LineNoise` port
    (`shared.method.ports`): the detector noise a noise-matched database averages over."""

    profile: PerturbationProfile

    def __call__(self, lines_px: np.ndarray, rng: np.random.Generator) -> PerturbedLines:
        return perturb_lines(lines_px, self.profile, rng)


def _direction(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit directions (M, 2) from a to b (zero for zero-length segments) and lengths (M,)."""
    d = b - a
    length = np.hypot(d[:, 0], d[:, 1])
    u = np.divide(d, length[:, None], out=np.zeros_like(d), where=length[:, None] > 0.0)
    return u, length


def _edge_loss(
    a: np.ndarray, b: np.ndarray, src: np.ndarray, p: PerturbationProfile,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = len(a)
    u, length = _direction(a, b)
    # one draw decides the outcome: lost [0, loss_p), fragmented [loss_p, loss_p + fragment_p)
    r = rng.random(n)
    lost = r < p.loss_p
    pieces = np.ones(n, dtype=np.int64)
    lo_k, hi_k = p.fragment_pieces
    k = rng.integers(lo_k, hi_k + 1, n)
    gaps = rng.uniform(*p.fragment_gap_px, (n, hi_k - 1))
    gaps[np.arange(hi_k - 1)[None, :] >= (k - 1)[:, None]] = 0.0
    # piece lengths share what the gaps leave, as uniform spacings (flat Dirichlet)
    w = rng.exponential(1.0, (n, hi_k))
    w[np.arange(hi_k)[None, :] >= k[:, None]] = 0.0
    remaining = length - gaps.sum(axis=1)
    # a segment too short to hold its gaps stays whole
    fragmented = (~lost) & (r < p.loss_p + p.fragment_p) & (remaining > 0.0)
    pieces[fragmented] = k[fragmented]
    pieces[lost] = 0

    piece_len = w / w.sum(axis=1, keepdims=True) * remaining[:, None]
    # along-line start and end of piece j: starts_j = sum_{i<j} (len_i + gap_i)
    step = piece_len.copy()
    step[:, :-1] += gaps
    starts = np.concatenate([np.zeros((n, 1)), np.cumsum(step, axis=1)[:, :-1]], axis=1)
    ends = starts + piece_len

    line = np.repeat(np.arange(n), pieces)
    j = np.arange(len(line)) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    whole = pieces[line] == 1
    s0 = np.where(whole, 0.0, starts[line, j])[:, None]
    s1 = np.where(whole, length[line], ends[line, j])[:, None]
    new_a = np.where(whole[:, None], a[line], a[line] + u[line] * s0)
    new_b = np.where(whole[:, None], b[line], a[line] + u[line] * s1)
    return new_a, new_b, src[line]


def _geometric_approximation(
    a: np.ndarray, b: np.ndarray, src: np.ndarray, p: PerturbationProfile,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    u, _ = _direction(a, b)
    move = rng.normal(0.0, p.approximation_sigma_px, (len(a), 2))
    a = a + u * move[:, :1]
    b = b + u * move[:, 1:]
    u, length = _direction(a, b)
    split = length > p.split_length_px
    side = rng.choice(np.array([-1.0, 1.0]), len(a))
    normal = np.stack([-u[:, 1], u[:, 0]], axis=1)
    joint = 0.5 * (a + b) + normal * (side * p.split_offset_px)[:, None]
    # each split segment becomes (a, joint), (joint, b), in that order
    count = np.where(split, 2, 1)
    seg = np.repeat(np.arange(len(a)), count)
    second = np.zeros(len(seg), dtype=bool)
    second[np.cumsum(count)[split] - 1] = True
    first_of_split = split[seg] & ~second
    new_a = np.where(second[:, None], joint[seg], a[seg])
    new_b = np.where(first_of_split[:, None], joint[seg], b[seg])
    return new_a, new_b, src[seg]


def _corner_loss(
    a: np.ndarray, b: np.ndarray, src: np.ndarray, p: PerturbationProfile,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    u, length = _direction(a, b)
    lost = rng.random((len(a), 2)) < p.corner_loss_p
    retract = rng.uniform(*p.corner_retract_px, (len(a), 2)) * lost
    total = retract.sum(axis=1)
    keep = (total < length) | (total == 0.0)
    a = a + u * retract[:, :1]
    b = b - u * retract[:, 1:]
    return a[keep], b[keep], src[keep]


def _source_t(lines: np.ndarray, out: np.ndarray, src: np.ndarray) -> np.ndarray:
    origin = lines[src, :2]
    d = lines[src, 2:] - origin
    dd = np.einsum("ij,ij->i", d, d)
    t = np.empty((len(out), 2))
    for e in range(2):
        num = np.einsum("ij,ij->i", out[:, 2 * e: 2 * e + 2] - origin, d)
        t[:, e] = np.divide(num, dd, out=np.full(len(out), float(e)), where=dd > 0.0)
    return t


# -- sources 6-7: stereo disparities ----------------------------------------------------------


@dataclass(frozen=True)
class PerturbedDisparity:
    """Perturbed disparities, same shape as the input.

    disparity_px: u_left - u_right [px]; NaN where not valid.
    valid: disparity > min_disparity_px (a non-positive disparity cannot be triangulated; the
        caller drops the segments with an invalid endpoint).
    gross: where a gross mismatch (source 7) was drawn.
    """

    disparity_px: np.ndarray
    valid: np.ndarray
    gross: np.ndarray


def perturb_disparity(
    disparity_px: np.ndarray,
    profile: PerturbationProfile,
    rng: np.random.Generator,
    *,
    min_disparity_px: float = 0.0,
) -> PerturbedDisparity:
    """Apply sources 6 and 7 to disparities of any shape (one value per endpoint) [px].

    6: the right endpoint's x is off by N(0, corner_match_sigma) along the epipolar line, which
       changes the disparity by the same amount.
    7: N(0, stereo_match_sigma) on every disparity, except that with gross_mismatch_p the error
       is instead a gross mismatch of random sign and magnitude U[gross_mismatch_px].
    Results at or below `min_disparity_px` are marked invalid and set to NaN, never clipped.
    """
    d = np.array(disparity_px, dtype=np.float64)  # a copy
    gross = np.zeros(d.shape, dtype=bool)
    # source 6: corner match error along the epipolar line (u_right += e, so d -= e)
    if profile.is_active("corner_match"):
        d -= rng.normal(0.0, profile.corner_match_sigma_px, d.shape)
    # source 7: stereo match error, with gross mismatches
    if profile.is_active("stereo_match"):
        fine = rng.normal(0.0, profile.stereo_match_sigma_px, d.shape)
        gross = rng.random(d.shape) < profile.gross_mismatch_p
        magnitude = rng.uniform(*profile.gross_mismatch_px, d.shape)
        sign = rng.choice(np.array([-1.0, 1.0]), d.shape)
        d += np.where(gross, sign * magnitude, fine)
    valid = d > min_disparity_px
    d[~valid] = np.nan
    return PerturbedDisparity(d, valid, gross)


# -- source 8: camera calibration -------------------------------------------------------------


def true_rig(nominal: StereoRig, profile: PerturbationProfile) -> StereoRig:
    """The rig that really forms the images (source 8); the robot believes in `nominal`."""
    if not profile.is_active("calibration"):
        return nominal
    focal = 1.0 + profile.focal_error_frac
    dcx, dcy = profile.principal_point_error_px
    return nominal.with_(
        baseline_m=nominal.baseline_m * (1.0 + profile.baseline_error_frac),
        fx_px=nominal.fx_px * focal,
        fy_px=nominal.fy_px * focal,
        cx_px=nominal.cx_px + dcx,
        cy_px=nominal.cy_px + dcy,
        rotation_error=rotation_xyz(*profile.rotation_error_rad) @ nominal.rotation_error,
    )
