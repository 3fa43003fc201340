"""A sign's z-depth and facade normal from one colour image by geometry alone, with no model files
(depth.source 'geometric').

A level camera looks at a vertical facade (frames as in docs/geometry.md: top view x forward, y left; optical frame
x right, y down, z forward). A horizontal line on a facade whose top-view direction is (cos θ, sin θ) has the
optical direction D = (-sin θ, 0, cos θ), so every such line (the board's edges, the fascia, window rows, brick
courses, the text's top and base lines) passes through the vanishing point V = K D = (cx cos θ - fx sin θ,
cy cos θ, cos θ) on the horizon row v = cy. V gives θ, and with it the facade normal (sin θ, -cos θ), whatever the
distance.

Normal:
- Segments: OpenCV's line segment detector (Canny and the probabilistic Hough transform where the installed OpenCV
  has none) in a band around the sign: its columns and BAND_WIDTHS box widths either side, from the image top down to
  the horizon (the ground never shows above it, whatever the camera height) or to the sign's bottom if that is lower.
  Short and near-vertical segments are dropped (vertical edges meet the horizon anywhere). The text's ink top and
  base lines, fitted to the measured ink, are two more.
- Fit: a segment alone fixes a hypothesis (where its line meets the horizon row); a segment supports a hypothesis
  when its end lies within INLIER_PX of the line from its midpoint to V. The hypothesis with the longest support
  is refined by Gauss-Newton on those residuals (pixels, so every segment's end counts alike).
- Fronto-parallel facade (the paper's degenerate case): its lines are parallel in the image and V is at infinity,
  cos θ = 0. V is kept homogeneous, so this is no special case for the fit; `VanishingFit.column_px` is None and the
  normal is the optical axis.
- Confidence: support (inlier length over FULL_SUPPORT_WIDTHS box widths, at most 1) x agreement (1 - the length of
  lines the best rival explains and the winner does not, over the winner's; a rival is RIVAL_DEG or more away) x
  precision (1 / (1 + (σθ / 3°)²)).

Scale (the one number the normal leaves open: a sign's image height is fy H / Z):
- ground: the camera's height h above the ground is fixed on a robot, so the row v_b where the facade meets the
  ground is at z-depth fy h / (v_b - cy). Candidates for that base line are the lines through V below the sign
  whose grey step, averaged along the line over the sign's columns, stands out (`ground_candidates`). A kerb or a
  paving joint parallel to the facade points at V too, and a plinth's top or a contact shadow is as straight as
  the foot, so several lines compete. Alone, the ground takes the lowest, its confidence divided by their number:
  a wrong pick then errs near (a kerb, a joint), and the robot stops short instead of driving at the wall. The
  foot is among the candidates in 96 to 98 % of the views of both evaluated worlds, but no local rule tried (the
  lowest, the highest, the most continuous) picks it in more than a third of them;
- board: a POI whose board height H is known (`PoiSpec.sign_height_m`): Z = fy H / h, h the sign's image height at
  its centre column;
- both: the ground line nearest the board, when within AGREE_SIGMAS of their combined error (in log depth), is
  averaged with it by inverse variance (`combine_scales`). When no line agrees, one of them is wrong (a
  mis-measured board; a hidden foot, a plinth or a kerb taken for it): the nearer of the two is the sign's depth,
  its cue "disputed", and the agent's measuring leg settles it as for a POI with no board height.

Two views (a known drive toward the sign): `two_view_depth`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from agent.kernel.interfaces import Frame, Intrinsics
from agent.perception.facade import ANGLE_SCALE_RAD, BAND_WIDTHS, NormalEstimate
from agent.perception.sources import SignGeometry, SignImage

MIN_SEGMENT_PX = 10.0
MAX_SLOPE_DEG = 75.0         # steeper segments are dropped: a vertical edge meets the horizon at any column
HORIZON_MARGIN_PX = 3.0      # segments this close to the horizon row say nothing about V
INLIER_PX = 1.5              # a segment's end within this of the line from its midpoint to V supports V
MIN_INLIERS = 2
FULL_SUPPORT_WIDTHS = 2.0    # the normal's support is full with this many box widths of lines agreeing
RIVAL_DEG = 5.0              # a hypothesis this far from the winner is a rival, not the same facade
SIGMA_FLOOR_PX = 0.3         # segment ends are not better placed than this, however well they agree
MAX_GN_STEPS = 20
MIN_TEXT_LINE_POINTS = 3
# ground
MIN_GROUND_ROWS_PX = 3.0     # a base line closer to the horizon than this is too far to give a depth
MIN_STEP_GREY = 1.0          # a line's mean grey step (per pixel across it) must be at least this ...
PEAK_SIGMAS = 4.0            # ... and this many robust spreads of the profile
MIN_LINE_SUPPORT = 0.25      # share of the sign's columns that must step with the line
ROW_SIGMA_PX = 0.5           # one-sigma error of a line's row at the sign's column
# scale
BOARD_SIGMA_FLOOR = 0.05     # one-sigma relative error of a board depth from the ink and the template's ratio: the
                             # median |error| was 2.5 and 4 % in the two evaluated worlds (0.67 sigma)
DEPTH_SCALE_REL = 0.05       # relative depth error at which the depth confidence halves
AGREE_SIGMAS = 3.0
GROUND_CUE = "ground"        # the scale cue of the ground alone ...
DISPUTED_CUE = "disputed"    # ... and of a board and ground that disagree: the nearer of the two
LEG_CUES = frozenset({GROUND_CUE, DISPUTED_CUE})  # scales a measuring leg replaces (agent.state_machine)


class GeometryError(ValueError):
    """The image does not show enough of the facade or the ground to measure the sign's geometry."""


# --- segments ---------------------------------------------------------------------------------------------------

def segment_detector():
    """OpenCV's line segment detector, or None where the installed OpenCV has none (4.1 to 4.5.0 raise on it)."""
    try:
        return cv2.createLineSegmentDetector(cv2.LSD_REFINE_STD)
    except (AttributeError, cv2.error):
        return None


def detect_segments(gray: np.ndarray, detector=None) -> np.ndarray:
    """Line segments (N x 4: x1 y1 x2 y2, pixels) of a grey image, at least MIN_SEGMENT_PX long and at most
    MAX_SLOPE_DEG from horizontal; with no detector, Canny edges and the probabilistic Hough transform."""
    if detector is not None:
        found = detector.detect(gray)[0]
    else:
        edges = cv2.Canny(gray, 50, 150)
        found = cv2.HoughLinesP(edges, 1, np.pi / 720, 20, minLineLength=MIN_SEGMENT_PX, maxLineGap=2)
    if found is None:
        return np.zeros((0, 4))
    seg = found.reshape(-1, 4).astype(np.float64)
    dx, dy = seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]
    keep = (np.hypot(dx, dy) >= MIN_SEGMENT_PX) & (np.abs(dy) <= np.tan(np.radians(MAX_SLOPE_DEG)) * np.abs(dx))
    return seg[keep]


def text_line_segments(sign: SignImage) -> np.ndarray:
    """The text's ink top and base lines as two segments (least-squares lines through the points, from the first
    point's column to the last's), where enough ink points were measured."""
    out = []
    for points in (sign.text_top_px, sign.text_base_px):
        if len(points) < MIN_TEXT_LINE_POINTS:
            continue
        vx, vy, x0, y0 = cv2.fitLine(np.asarray(points, np.float32), cv2.DIST_L2, 0, 0.01, 0.01).ravel()
        if abs(vx) < 1e-6:
            continue
        xs = np.array([points[:, 0].min(), points[:, 0].max()], np.float64)
        ys = y0 + (xs - x0) * vy / vx
        out.append([xs[0], ys[0], xs[1], ys[1]])
    return np.array(out, np.float64).reshape(-1, 4)


# --- the vanishing point ----------------------------------------------------------------------------------------

def vanishing_point(theta: float, intrinsics: Intrinsics) -> np.ndarray:
    """Homogeneous image point where lines of a facade with top-view direction (cos θ, sin θ) meet."""
    k = intrinsics
    c, s = math.cos(theta), math.sin(theta)
    return np.array([k.cx * c - k.fx * s, k.cy * c, c])


def segment_thetas(segments: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """The facade direction θ in (-π/2, π/2] that each segment's own line gives: where it meets the horizon row."""
    k = intrinsics
    ones = np.ones((len(segments), 1))
    lines = np.cross(np.hstack([segments[:, :2], ones]), np.hstack([segments[:, 2:], ones]))
    v = np.cross(lines, np.array([0.0, 1.0, -k.cy]))
    return _as_axis(np.arctan2(-(v[:, 0] - k.cx * v[:, 2]) / k.fx, v[:, 2]))


def _as_axis(theta):
    """θ and θ + π are one facade direction: the one in (-π/2, π/2]."""
    return np.pi / 2 - np.mod(np.pi / 2 - theta, np.pi)


def residuals_px(segments: np.ndarray, theta: float | np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Distance (pixels, signed) of each segment's second end from the line through its midpoint and V(θ); for an
    array of θ, one row per θ."""
    thetas = np.atleast_1d(theta)
    ones = np.ones((len(segments), 1))
    mid = np.hstack([(segments[:, :2] + segments[:, 2:]) / 2.0, ones])
    end = np.hstack([segments[:, 2:], ones])
    vps = np.stack([vanishing_point(t, intrinsics) for t in thetas])
    lines = np.cross(mid[None, :, :], vps[:, None, :])
    r = np.sum(lines * end[None], axis=2) / np.maximum(np.hypot(lines[..., 0], lines[..., 1]), 1e-12)
    return r if np.ndim(theta) else r[0]


@dataclass(frozen=True)
class VanishingFit:
    """The facade direction θ (top view, in (-π/2, π/2]) and its one-sigma error, the vanishing point's column
    (None at infinity: a fronto-parallel facade), which segments agreed, and the fit's confidence terms."""

    theta: float
    sigma_rad: float
    column_px: float | None
    inliers: np.ndarray
    support_px: float
    agreement: float
    precision: float

    def normal(self, towards: tuple[float, float]) -> tuple[float, float]:
        """Unit top-view facade normal pointing back at the camera from the point `towards` (n . P < 0)."""
        n = np.array([math.sin(self.theta), -math.cos(self.theta)])
        return tuple(float(x) for x in (-n if n @ np.asarray(towards) > 0 else n))


def fit_vanishing_point(segments: np.ndarray, intrinsics: Intrinsics) -> VanishingFit:
    """The horizon vanishing point most segments agree on, refined on them (see the module docstring)."""
    informative = np.maximum(np.abs(segments[:, 1] - intrinsics.cy), np.abs(segments[:, 3] - intrinsics.cy))
    segments = segments[informative > HORIZON_MARGIN_PX]
    if len(segments) < MIN_INLIERS:
        raise GeometryError(f"only {len(segments)} straight line(s) around the sign: no vanishing point")
    lengths = np.hypot(segments[:, 2] - segments[:, 0], segments[:, 3] - segments[:, 1])
    hypotheses = segment_thetas(segments, intrinsics)
    supports = np.abs(residuals_px(segments, hypotheses, intrinsics)) <= INLIER_PX
    best = int(np.argmax(supports @ lengths))
    theta = _refine(segments, float(hypotheses[best]), intrinsics)
    r = residuals_px(segments, theta, intrinsics)
    inliers = np.abs(r) <= INLIER_PX
    if inliers.sum() < MIN_INLIERS:
        raise GeometryError(f"the lines around the sign do not meet: {int(inliers.sum())} agree on a vanishing point")
    jac = _jacobian(segments[inliers], theta, intrinsics)
    scatter = max(SIGMA_FLOOR_PX, float(np.sqrt(np.sum(r[inliers] ** 2) / (inliers.sum() - 1))))
    sigma = scatter / max(float(np.sqrt(np.sum(jac ** 2))), 1e-12)
    # a rival counts only the lines it explains and the winner does not: a second facade, not the same lines
    # read with a looser vanishing point
    apart = np.abs(_as_axis(hypotheses - theta))
    rivals = (supports[apart >= math.radians(RIVAL_DEG)] & ~inliers) @ lengths
    won = float(lengths[inliers].sum())
    agreement = 1.0 - (min(float(rivals.max()), won) / won if len(rivals) else 0.0)
    w = math.cos(theta)
    column = None if abs(w) < 1e-12 else intrinsics.cx - intrinsics.fx * math.tan(theta)
    return VanishingFit(theta, sigma, column, inliers, won, agreement, 1.0 / (1.0 + (sigma / ANGLE_SCALE_RAD) ** 2))


def _jacobian(segments: np.ndarray, theta: float, intrinsics: Intrinsics, step: float = 1e-7) -> np.ndarray:
    return (residuals_px(segments, theta + step, intrinsics) - residuals_px(segments, theta - step, intrinsics)) / (
        2 * step)


def _refine(segments: np.ndarray, theta: float, intrinsics: Intrinsics) -> float:
    """Gauss-Newton on the residuals of the segments that support θ, the support re-chosen at every step."""
    for _ in range(MAX_GN_STEPS):
        inliers = np.abs(residuals_px(segments, theta, intrinsics)) <= INLIER_PX
        if inliers.sum() < MIN_INLIERS:
            break
        jac = _jacobian(segments[inliers], theta, intrinsics)
        step = float(jac @ residuals_px(segments[inliers], theta, intrinsics)) / max(float(jac @ jac), 1e-24)
        theta -= step
        if abs(step) < 1e-10:
            break
    return float(_as_axis(theta))


# --- scale ------------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ScaleCue:
    """One estimate of the sign's z-depth: the cue, depth, one-sigma error of its log, confidence in [0, 1]."""

    cue: str
    z_m: float
    sigma_log: float
    confidence: float


def ground_candidates(gray: np.ndarray, fit: VanishingFit, intrinsics: Intrinsics, sign: SignImage,
                      camera_height_m: float) -> list[ScaleCue]:
    """The lines below the sign that point at V and could be the facade's base, lowest (nearest) first, each as the
    depth it would give: fy h / (v - cy), v its row at the sign's centre column.

    The image under the sign is resampled (cv2.remap) along the lines through V, one line per row v of the centre
    column, over the sign's columns; the mean grey step across each line is a profile over v. Averaged along whole
    lines, a wall's foot a few grey levels off the ground shows, where an edge detector sees only noise. Its peaks
    are the candidates, placed to sub-pixel precision by a parabola; a peak counts when it stands PEAK_SIGMAS above
    the profile's robust spread and at least MIN_LINE_SUPPORT of the columns step the same way by half as much."""
    k, u = intrinsics, sign.centre_column_px
    h, w = gray.shape
    cols = np.arange(max(0, math.ceil(sign.quad[:, 0].min())), min(w - 1, math.floor(sign.quad[:, 0].max())) + 1)
    first = max(float(sign.quad[:, 1].max()), k.cy + MIN_GROUND_ROWS_PX)
    rows = np.arange(math.ceil(first), h, dtype=np.float64)
    if len(cols) < 2 or len(rows) < 3:
        return []
    lines = np.cross(np.stack([np.full_like(rows, u), rows, np.ones_like(rows)], axis=1), vanishing_point(fit.theta, k))
    map_y = -(lines[:, 0:1] * cols[None, :] + lines[:, 2:3]) / lines[:, 1:2]
    map_x = np.repeat(cols[None, :].astype(np.float32), len(rows), axis=0)
    strip = cv2.remap(gray.astype(np.float32), map_x, map_y.astype(np.float32), cv2.INTER_LINEAR)
    inside = (map_y >= 0) & (map_y <= h - 1)
    step = np.full(strip.shape, np.nan)
    step[1:-1] = (strip[2:] - strip[:-2]) / 2.0
    step[~(inside & np.roll(inside, 1, axis=0) & np.roll(inside, -1, axis=0))] = np.nan
    counted = np.sum(np.isfinite(step), axis=1)
    with np.errstate(invalid="ignore"):
        profile = np.where(counted >= 2, np.nansum(step, axis=1) / np.maximum(counted, 1), 0.0)
    spread = 1.4826 * float(np.median(np.abs(profile - np.median(profile))))
    strength = np.abs(profile)
    out = []
    for i in range(1, len(rows) - 1):
        if not (strength[i] >= strength[i - 1] and strength[i] > strength[i + 1]):
            continue
        if strength[i] < max(MIN_STEP_GREY, PEAK_SIGMAS * spread):
            continue
        with np.errstate(invalid="ignore"):  # nan (off the image) never steps
            same = np.count_nonzero(step[i] * np.sign(profile[i]) >= 0.5 * strength[i]) / max(counted[i], 1)
        if same < MIN_LINE_SUPPORT:
            continue
        a, b, c = strength[i - 1], strength[i], strength[i + 1]
        v = rows[i] + 0.5 * (a - c) / (a - 2 * b + c)
        offset = v - k.cy
        out.append(ScaleCue(GROUND_CUE, k.fy * camera_height_m / offset, ROW_SIGMA_PX / offset, float(same)))
    return out[::-1]


def board_scale(sign: SignImage, board_height_m: float, intrinsics: Intrinsics) -> ScaleCue:
    """Z = fy H / h from the board's known height and its image height at its centre column."""
    sigma = math.hypot(sign.height_sigma_px / sign.height_px, BOARD_SIGMA_FLOOR)
    return ScaleCue("board", intrinsics.fy * board_height_m / sign.height_px, sigma, _depth_confidence(sigma))


def combine_scales(board: ScaleCue | None, ground: list[ScaleCue]) -> ScaleCue:
    """The sign's z-depth from the cues there are (see the module docstring). Raises GeometryError with none.

    With both, the ground line nearest the board (in units of their combined error) is taken for the wall's foot
    and averaged with it by inverse variance; every line within AGREE_SIGMAS could be the foot, so the confidence
    is divided by their number (brick courses under the sign leave it low). On both evaluated worlds the nearest
    line gave a third of the error of a likelihood-weighted mixture of the agreeing lines. When no line agrees, the
    board is mis-measured or the ground's lines are not the wall's foot (hidden, or a plinth, a kerb, a joint):
    either can be wrong, so the nearer of the board's depth and the ground's alone is taken (cue "disputed"), for
    the agent's measuring leg to settle; whichever is wrong, the robot stops short rather than drive at the
    wall."""
    if board is not None:
        if not ground:
            return board
        gaps = np.array([abs(math.log(g.z_m / board.z_m)) / math.hypot(g.sigma_log, board.sigma_log)
                         for g in ground])
        agreeing = int(np.sum(gaps <= AGREE_SIGMAS))
        if agreeing:
            g = ground[int(np.argmin(gaps))]
            wb, wg = board.sigma_log ** -2, g.sigma_log ** -2
            log_z = (wb * math.log(board.z_m) + wg * math.log(g.z_m)) / (wb + wg)
            sigma = (wb + wg) ** -0.5
            return ScaleCue("board+ground", math.exp(log_z), sigma, _depth_confidence(sigma) / agreeing)
    if not ground:
        raise GeometryError("no scale: the POI has no board height and no ground line shows below the sign")
    lowest = ground[0]
    alone = ScaleCue(GROUND_CUE, lowest.z_m, lowest.sigma_log,
                     lowest.confidence * _depth_confidence(lowest.sigma_log) / len(ground))
    if board is None:
        return alone
    nearer = min(board, alone, key=lambda cue: cue.z_m)
    return ScaleCue(DISPUTED_CUE, nearer.z_m, nearer.sigma_log, min(board.confidence, alone.confidence))


def _depth_confidence(sigma_log: float) -> float:
    return 1.0 / (1.0 + (sigma_log / DEPTH_SCALE_REL) ** 2)


@dataclass(frozen=True)
class TwoViewDepth:
    """z-depths of a sign before and after a drive toward it, with their one-sigma errors (metres)."""

    z_before_m: float
    z_after_m: float
    sigma_before_m: float
    sigma_after_m: float


def two_view_depth(drive_m: float, height_before_px: float, height_after_px: float, sigma_height_px: float = 0.5,
                   sigma_drive_m: float = 0.0) -> TwoViewDepth:
    """The sign's z-depth from its image height before (h1) and after (h2) driving `drive_m` straight at it along
    the optical axis: h = fy H / Z in both views, so Z1 = d h2 / (h2 - h1) and Z2 = Z1 - d = d h1 / (h2 - h1). Any
    fixed vertical extent of the sign will do (its text, its board): H cancels. Errors propagated to first order,
    the heights' independent: dZ/dh1 = d h2 / Δ², dZ/dh2 = -d h1 / Δ² for both views, dZ1/dd = h2 / Δ,
    dZ2/dd = h1 / Δ. Raises ValueError unless the drive is forward and the sign grew."""
    values = (drive_m, height_before_px, height_after_px, sigma_height_px, sigma_drive_m)
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"two-view depth needs finite numbers, got {values}")
    if drive_m <= 0 or height_before_px <= 0 or sigma_height_px < 0 or sigma_drive_m < 0:
        raise ValueError(f"two-view depth needs a forward drive and positive heights, got drive {drive_m} m, "
                         f"heights {height_before_px} -> {height_after_px} px")
    grew = height_after_px - height_before_px
    if grew <= 0:
        raise ValueError(f"the sign did not grow over a {drive_m:.2f} m drive toward it "
                         f"({height_before_px:.1f} -> {height_after_px:.1f} px): no depth from two views")
    z1, z2 = drive_m * height_after_px / grew, drive_m * height_before_px / grew
    from_heights = drive_m * sigma_height_px / grew ** 2 * math.hypot(height_after_px, height_before_px)
    return TwoViewDepth(z1, z2, math.hypot(from_heights, height_after_px / grew * sigma_drive_m),
                        math.hypot(from_heights, height_before_px / grew * sigma_drive_m))


# --- the depth source -------------------------------------------------------------------------------------------

class GeometricDepth:
    """The geometric depth source: the sign's z-depth and facade normal from vanishing lines, the ground line and
    the board's height (see the module docstring). `camera_height_m`: the optical centre's height above the ground
    (the mount's z_m); None or 0 leaves the ground out."""

    name = "geometric"

    def __init__(self, camera_height_m: float | None) -> None:
        if camera_height_m is not None and not (math.isfinite(camera_height_m) and camera_height_m >= 0):
            raise ValueError(f"geometric depth: camera height {camera_height_m} m must be >= 0")
        self.camera_height_m = camera_height_m or None
        self.detector = segment_detector()

    def facade_normal(self, frame: Frame, sign: SignImage) -> NormalEstimate:
        """The facade normal from its vanishing lines alone (no scale: `distance_m` is None), for a depth source
        whose own fit of the facade is less sure (`perception.vanishing_normals`)."""
        return self._vanishing(frame, sign, cv2.cvtColor(frame.color, cv2.COLOR_BGR2GRAY))[1]

    def _vanishing(self, frame: Frame, sign: SignImage, gray: np.ndarray
                   ) -> tuple[VanishingFit, NormalEstimate, float]:
        """The vanishing-point fit, the normal it gives and that normal's support (see the module docstring)."""
        k = frame.intrinsics
        h, w = gray.shape
        x0, x1 = float(sign.quad[:, 0].min()), float(sign.quad[:, 0].max())
        reach = BAND_WIDTHS * (x1 - x0)
        c0, c1 = max(0, int(math.floor(x0 - reach))), min(w, int(math.ceil(x1 + reach)) + 1)
        facade_bottom = max(k.cy - HORIZON_MARGIN_PX, float(sign.quad[:, 1].max()))
        segments = detect_segments(gray[:min(h, int(math.ceil(facade_bottom)) + 1), c0:c1], self.detector)
        facade = segments[np.maximum(segments[:, 1], segments[:, 3]) <= facade_bottom] + [c0, 0, c0, 0]
        fit = fit_vanishing_point(np.vstack([facade, text_line_segments(sign)]), k)
        normal = fit.normal((1.0, -(sign.centre_column_px - k.cx) / k.fx))
        support = min(1.0, fit.support_px / (FULL_SUPPORT_WIDTHS * max(x1 - x0, 1.0)))
        return fit, NormalEstimate(normal, support * fit.agreement * fit.precision, "vanishing", len(facade),
                                   float(fit.inliers.mean())), support

    def sign_geometry(self, frame: Frame, sign: SignImage, board_height_m: float | None) -> SignGeometry:
        k = frame.intrinsics
        gray = cv2.cvtColor(frame.color, cv2.COLOR_BGR2GRAY)
        fit, estimate, support = self._vanishing(frame, sign, gray)
        ground = (ground_candidates(gray, fit, k, sign, self.camera_height_m)
                  if self.camera_height_m is not None else [])
        board = board_scale(sign, board_height_m, k) if board_height_m and sign.is_sign_height else None
        scale = combine_scales(board, ground)
        normal = estimate.normal
        ray = (1.0, -(sign.centre_column_px - k.cx) / k.fx)
        facing = float(np.dot(normal, ray))  # < 0: the facade is n . X = n . P, P = Z ray
        along_axis = scale.z_m * facing / normal[0] if normal[0] < -1e-6 else None
        estimate = replace(estimate, distance_m=-scale.z_m * facing)
        details = {"scale_cue": scale.cue, "depth_sigma_rel": scale.sigma_log,
                   "vanishing_column_px": "infinity" if fit.column_px is None else fit.column_px,
                   "normal_sigma_deg": math.degrees(fit.sigma_rad), "normal_support": support,
                   "normal_agreement": fit.agreement, "ground_lines": len(ground),
                   "z_board_m": board.z_m if board else None, "z_ground_m": ground[0].z_m if ground else None,
                   "scale_disputed": scale.cue == DISPUTED_CUE}
        return SignGeometry(scale.z_m, estimate, scale.confidence, along_axis, scale.cue, details)
