"""The facade's normal around a sign, in the top-view camera frame (x along the optical axis, y left).

Two ways, both returning a unit normal flipped to point back toward the camera:
- `fit_facade_normal`: the line of the plane the sign is on, fitted to back-projected depth points in a band left
  and right of the sign at the sign's height (each image column of the band gives one point from its median depth,
  so pixel noise averages out). The band may hold more than that plane: a corner, a side wall, a recessed or
  protruding neighbour, a pole. So the line is the sign's own (a sign sits flat on its facade), fitted robustly
  through the points nearest the sign, and followed out to either side while the points agree with it: it stops
  at a depth jump or a crease where the wall turns, and does not take in what lies beyond. It refuses
  (FacadeError) when no line through the sign's depth reaches far enough;
- `normal_from_estimate`: per-pixel normals from a normal estimator (OpenCV optical frame: x right, y down,
  z forward) averaged over the sign and rotated into the top view: optical z is top-view x, optical x is top-view -y
  (the y-down component is dropped: facades are vertical).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from agent.kernel.interfaces import Intrinsics

BAND_WIDTHS = 1.0          # the band reaches this many box widths left and right of the box
MAX_COLUMNS = 160          # columns sampled across the band (more adds time, not accuracy)
MIN_POINTS = 6
MIN_INLIER_SHARE = 0.2     # the sign's line must reach at least this share of the band's points (its box: 1/3)
# Inlier test on a point's relative depth deviation from a line, |x / x_line - 1| (stereo's depth error grows with
# the depth): TOLERANCE_SIGMAS robust sigmas of the scatter about the sign's own line, within these bounds.
MIN_TOLERANCE = 0.005
MAX_TOLERANCE = 0.03
TOLERANCE_SIGMAS = 2.5
MAX_GAP_SHARE = 0.08       # walking out from the sign, this share of the band's points disagreeing in a row ends it
MIN_SPAN_SHARE = 0.75      # the sign's line must reach across at least this share of the points nearest the sign
FULL_SUPPORT_SPAN = 2.0    # ... and is fully supported across this many times their span
MAX_PAIR_POINTS = 48       # the sign's line is searched among lines through pairs of up to this many of its points
JACKKNIFE_BLOCKS = 6       # runs of neighbouring points the angle's uncertainty is measured over
REFINE_ITERATIONS = 3
ANGLE_SCALE_RAD = math.radians(3.0)  # angle uncertainty at which the fit's confidence halves


@dataclass(frozen=True)
class NormalEstimate:
    """Unit top-view normal toward the camera, a confidence in [0, 1], and how it was obtained."""

    normal: tuple[float, float]
    confidence: float
    method: str
    points: int = 0
    inlier_share: float = 0.0
    residual_m: float = 0.0
    distance_m: float | None = None  # the fitted line's distance from the camera (a fit only)


class FacadeError(ValueError):
    """The facade normal could not be determined (too few depth points, degenerate geometry)."""


def facade_points(depth_m: np.ndarray, intrinsics: Intrinsics, quad: np.ndarray) -> np.ndarray:
    """Top-view points (x forward, y left; N x 2 metres): one per image column of the band around the sign,
    from the median of that column's valid depths over the sign's rows, left to right."""
    h, w = depth_m.shape
    x0, y0 = np.floor(quad.min(axis=0)).astype(int)
    x1, y1 = np.ceil(quad.max(axis=0)).astype(int) + 1
    reach = int(round(BAND_WIDTHS * (x1 - x0)))
    c0, c1 = max(0, x0 - reach), min(w, x1 + reach)
    r0, r1 = max(0, y0), min(h, y1)
    if c1 <= c0 or r1 <= r0:
        return np.zeros((0, 2))
    columns = np.unique(np.linspace(c0, c1 - 1, min(MAX_COLUMNS, c1 - c0)).round().astype(int))
    band = depth_m[r0:r1, columns].astype(np.float64)
    band[~(np.isfinite(band) & (band > 0))] = np.nan
    enough = np.sum(np.isfinite(band), axis=0) >= max(1, (r1 - r0) // 4)
    if not enough.any():
        return np.zeros((0, 2))
    z = np.nanmedian(band[:, enough], axis=0)
    u = columns[enough].astype(np.float64)
    return np.stack([z, -(u - intrinsics.cx) / intrinsics.fx * z], axis=1)


def fit_facade_normal(points: np.ndarray, poi_xy: tuple[float, float],
                      sign_depth_known: bool = True) -> NormalEstimate:
    """The line of the facade the sign is on, through the top-view points of the band around it (facade_points);
    the normal flipped so n . P < 0. `poi_xy` is the sign's centre: its ray says where the sign is in the band,
    and, when `sign_depth_known`, its depth (the median over its box) must lie on the line where it crosses the
    sign. Without it (no depth on the sign: stereo on a plain board) only the ray is used.

    The work is in inverse depth along the columns, where every line is straight: w = 1 / x = a + b s for the
    ray slope s = -y / x (and stereo's depth noise is even). The sign's own line is fitted robustly (MSAC over
    lines through pairs) to the points nearest its ray, about its box's share of the band; without the sign's
    depth, to the points nearest it on either side, each side's line tried. Its scatter there sets the inlier
    tolerance (exact depth: tight; stereo: its noise). Then the line is followed out from the sign to either
    side while the points agree with it, until more than MAX_GAP_SHARE of the band's points in a row do not (a
    depth jump, or a crease where the wall turns: a neighbour's points beyond are never taken in, even where some
    fall on the line), and refitted by least squares on what it reached.

    Confidence: how far the line reaches (full at FULL_SUPPORT_SPAN times the span of the points nearest the sign:
    then it is the facade's, not only the board's), times the share of those nearest points that agree with it,
    over one plus the squared angle uncertainty in units of ANGLE_SCALE_RAD; times the squared shortfall when the
    line holds less than MIN_INLIER_SHARE of the band, spans less than MIN_SPAN_SHARE of the sign or misses its depth. Raises
    FacadeError when no line holds three points or (the sign's depth not known) the two sides are not one line; a
    line that misses the sign's depth by more than its tolerance is kept, its confidence falling the same way."""
    n_points = len(points)
    if n_points < MIN_POINTS:
        raise FacadeError(f"only {n_points} facade depth points around the sign (need {MIN_POINTS})")
    pts = points[np.argsort(-points[:, 1] / points[:, 0], kind="stable")]
    s, w = -pts[:, 1] / pts[:, 0], 1.0 / pts[:, 0]
    sign_s = -poi_xy[1] / poi_xy[0]
    start = int(np.searchsorted(s, sign_s))  # points [:start] are left of the sign's ray, [start:] right of it
    max_gap = max(2, int(round(MAX_GAP_SHARE * n_points)))
    near_count = max(MIN_POINTS, int(round(n_points / (1 + 2 * BAND_WIDTHS))))
    near = np.sort(np.argsort(np.abs(s - sign_s), kind="stable")[:near_count])
    if sign_depth_known:
        found = _follow(s, w, near, start, max_gap)
    else:  # the sign's columns have no depth: the points nearest it on either side, each side's line tried
        sides = [seed for seed in (near[near < start], near[near >= start]) if len(seed) >= 3]
        tries = [_follow(s, w, seed, start, max_gap) for seed in sides]
        if 0 < start < n_points:  # points on both sides of the sign: its plane must reach both
            tries = [t for t in tries if t.run[:start].any() and t.run[start:].any()]
            if not tries:
                raise FacadeError("the facade left and right of the sign is not one line")
        if not tries:
            raise FacadeError("too few facade depth points next to the sign")
        found = max(tries, key=lambda t: int(t.run.sum()))
    run, tolerance = found.run, found.tolerance
    n_in = int(run.sum())
    if n_in < 3:
        raise FacadeError(f"no facade line through the sign: {n_in} of {n_points} points agree with one")
    # A line that holds too little of the band, or spans too little of the sign, may be the sign's plane seen
    # through stereo's noise or a neighbour's edge: kept, but doubtful (the agent then measures it again from
    # the line of sight), its confidence falling with the square of the shortfall.
    needed = max(MIN_POINTS, int(math.ceil(MIN_INLIER_SHARE * n_points)))
    span = float(np.ptp(s[run])) / max(float(np.ptp(s[near])), 1e-9)
    shortfall = min(1.0, n_in / needed, span / MIN_SPAN_SHARE)
    line = _weighted_line(s[run], w[run])
    if sign_depth_known:
        # the sign's depth is a median over its box, anywhere within the line's depths across the sign; a line
        # that misses it is doubtful too, the more the farther (stereo's median over a board is biased)
        across = 1.0 / (line[0] + line[1] * s[near][[0, -1]])
        miss = max(0.0, across.min() / poi_xy[0] - 1.0, poi_xy[0] / across.max() - 1.0)
        shortfall = min(shortfall, tolerance / max(miss, tolerance))
    # on the line, n' . P = 1 with n' = (a, -b): the unit normal toward the camera is -n' / |n'|, 1 / |n'| away
    outward = np.array([line[0], -line[1]])
    distance = 1.0 / float(np.linalg.norm(outward))
    normal = -outward * distance
    residual = float(np.sqrt(np.mean((pts[run] @ normal + distance) ** 2)))
    length = float(np.ptp(pts[run] @ np.array([-normal[1], normal[0]])))
    # a bias shared by all the runs moves none of them: the line is taken to know no more than a line through
    # JACKKNIFE_BLOCKS independent points as scattered as its own, over its length
    angle_sigma = max(_jackknife_angle_sigma(s[run], w[run], line),
                      residual * math.sqrt(12.0 / JACKKNIFE_BLOCKS) / max(length, 1e-9))
    share = n_in / n_points
    support = min(1.0, span / FULL_SUPPORT_SPAN) * found.agreement
    confidence = shortfall ** 2 * support / (1.0 + (angle_sigma / ANGLE_SCALE_RAD) ** 2)
    return NormalEstimate((float(normal[0]), float(normal[1])), float(confidence), "fit", n_points, share, residual,
                          distance)


@dataclass(frozen=True)
class _Stretch:
    run: np.ndarray    # the band's points the line reached
    tolerance: float   # the inlier tolerance its scatter on the seed asked for
    agreement: float   # the share of the seed within MAX_TOLERANCE of it


def _follow(s: np.ndarray, w: np.ndarray, seed: np.ndarray, start: int, max_gap: int) -> _Stretch:
    """The line through the `seed` points followed out from the sign (see fit_facade_normal)."""
    line, inliers = _robust_line(s[seed], w[seed])
    scatter = 1.4826 * float(np.median(_deviation(line[None], s[seed][inliers], w[seed][inliers])))
    tolerance = float(np.clip(TOLERANCE_SIGMAS * scatter, MIN_TOLERANCE, MAX_TOLERANCE))
    run = _stretches(_deviation(line[None], s, w) <= tolerance, start, max_gap)[0]
    for _ in range(REFINE_ITERATIONS):
        if run.sum() < 3:
            break
        line = _weighted_line(s[run], w[run])
        refined = _stretches(_deviation(line[None], s, w) <= tolerance, start, max_gap)[0]
        if np.array_equal(refined, run):
            break
        run = refined
    return _Stretch(run, tolerance, float(inliers.mean()))


def _robust_line(s: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(a, b) of the line w = a + b s through most of these points (MSAC over lines through pairs of them, each
    inlier within MAX_TOLERANCE scoring 1 - (deviation / MAX_TOLERANCE)^2), least squares on its inliers; and the
    inliers."""
    pick = np.unique(np.linspace(0, len(s) - 1, min(len(s), MAX_PAIR_POINTS)).round().astype(int))
    i, j = np.triu_indices(len(pick), 1)
    i, j = pick[i], pick[j]
    ok = np.abs(s[j] - s[i]) > 1e-9
    i, j = i[ok], j[ok]
    b = (w[j] - w[i]) / (s[j] - s[i])
    lines = np.stack([w[i] - b * s[i], b], axis=1)
    deviation = _deviation(lines, s, w)
    score = np.clip(1.0 - (deviation / MAX_TOLERANCE) ** 2, 0.0, None).sum(axis=1)
    inliers = deviation[int(np.argmax(score))] <= MAX_TOLERANCE
    return _weighted_line(s[inliers], w[inliers]), inliers


def _deviation(lines: np.ndarray, s: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Relative depth deviation |x / x_line - 1| of each point from each line (lines x points); inf where the line
    is behind the camera."""
    w_line = lines[:, :1] + lines[:, 1:] * s[None, :]
    return np.where(w_line > 0, np.abs(w_line / w[None, :] - 1.0), np.inf)


def _stretches(inliers: np.ndarray, start: int, max_gap: int) -> np.ndarray:
    """Per row of `inliers` (lines x points, in column order): the inliers reached walking left from start - 1 and
    right from start until more than `max_gap` points in a row are not inliers."""
    right = _walk(inliers[:, start:], max_gap)
    left = _walk(inliers[:, :start][:, ::-1], max_gap)[:, ::-1]
    return np.concatenate([left, right], axis=1)


def _walk(inliers: np.ndarray, max_gap: int) -> np.ndarray:
    if inliers.shape[1] == 0:  # no points on this side of the sign (its box at the band's edge)
        return inliers
    k = np.arange(inliers.shape[1])
    last_inlier = np.maximum.accumulate(np.where(inliers, k, -1), axis=1)
    beyond = (k - last_inlier) > max_gap
    stop = np.where(beyond.any(axis=1), beyond.argmax(axis=1), inliers.shape[1])
    return inliers & (k[None, :] < stop[:, None])


def _weighted_line(s: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(a, b) of the line w = a + b s by least squares weighted by 1 / w^2 (relative depth deviations)."""
    weight = 1.0 / w ** 2
    design = np.stack([np.ones_like(s), s], axis=1)
    return np.linalg.solve(design.T @ (design * weight[:, None]), design.T @ (weight * w))


def _jackknife_angle_sigma(s: np.ndarray, w: np.ndarray, line: np.ndarray) -> float:
    """One-sigma uncertainty (radians) of the line's top-view angle by the jackknife over JACKKNIFE_BLOCKS runs of
    neighbouring points, each left out in turn: depth errors that run along the band (stereo's matching window)
    move a whole run together, which a point-by-point covariance would take for independent noise."""
    blocks = np.array_split(np.arange(len(s)), JACKKNIFE_BLOCKS)
    left_out = np.array([math.atan2(-b, a) for a, b in
                         (_weighted_line(np.delete(s, block), np.delete(w, block)) for block in blocks)])
    turn = np.angle(np.exp(1j * (left_out - math.atan2(-line[1], line[0]))))
    n = JACKKNIFE_BLOCKS
    return math.sqrt((n - 1) / n * float(np.sum((turn - turn.mean()) ** 2)))


def normal_from_estimate(normals: np.ndarray, quad: np.ndarray, poi_xy: tuple[float, float]) -> NormalEstimate:
    """Mean of the valid per-pixel optical-frame normals inside the quad, as a top-view unit normal toward the
    camera. Confidence is the mean resultant length of the top-view directions (1 when they all agree)."""
    h, w = normals.shape[:2]
    mask = np.zeros((h, w), np.uint8)
    cv2.fillPoly(mask, [np.round(quad).astype(np.int32)], 1)
    n = normals[mask.astype(bool)].astype(np.float64)
    length = np.linalg.norm(n, axis=1)
    n = n[np.isfinite(length) & (length > 0.5) & (length < 1.5)]
    top = np.stack([n[:, 2], -n[:, 0]], axis=1)  # optical z -> top x, optical x (right) -> top -y
    top_len = np.linalg.norm(top, axis=1)
    top = top[top_len > 1e-6] / top_len[top_len > 1e-6, None]
    if len(top) < MIN_POINTS:
        raise FacadeError(f"only {len(top)} valid normals on the sign (need {MIN_POINTS})")
    mean = top.mean(axis=0)
    resultant = float(np.hypot(*mean))
    if resultant < 1e-6:
        raise FacadeError("the normals on the sign cancel out: no dominant facade direction")
    normal = mean / resultant
    if normal @ np.asarray(poi_xy) > 0:
        normal = -normal
    return NormalEstimate((float(normal[0]), float(normal[1])), resultant, "estimator", len(top), 1.0, 0.0)
