"""Measuring a matched sign in the camera frame: bearing, z-depth, facade normal, height ratio, confidence.

Everything stays in the camera's top-view frame (x along the optical axis, y left); the camera mount is applied by
the planner, not here.
- bearing from the sign centre's column (where the diagonals of the sign's trapezoid cross, not the middle of the
  box): atan2(-(u - cx) / fx, 1), so right of centre is negative;
- POI z-depth: median of the valid depths inside the box (inf, nan, <= 0 are no return); when too few (stereo finds
  nothing to match on a plain board), where the sign centre's ray meets the facade line fitted beside the sign;
- centre z-depth: median over a small window at the image centre, None when it has no valid depth;
- facade normal: fitted to the depth around the sign, or averaged from a normal estimator's output;
- height ratio: the sign's height over the image height, from its vertical edges (height, not width, since width
  shrinks with the viewing angle). The text's ink height is measured at the left and right ends of the rectified
  box (a box's own edges include the detector's margin, which is several pixels whatever the text size, so they
  overstate small, far text) and averaged; `sign_to_text` (the sign's height over its text's height, from the
  POI's template) turns it into the sign's height. Without it the ratio is the text's.

A sign-geometry source (the geometric one) replaces the depth map: it is given the sign's place in the image
(`SignImage`: its centre column, its height there, the ink's top and base lines) and returns the z-depth and the
facade normal itself; bearing and height ratio are measured as above.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import cv2
import numpy as np

from agent.geometry import PoiObservation
from agent.perception.facade import (FacadeError, NormalEstimate, facade_points, fit_facade_normal,
                                     normal_from_estimate)
from agent.perception.sources import SignGeometry, SignImage
from agent.kernel.interfaces import Intrinsics

MIN_VALID_DEPTH_PX = 5
MIN_VALID_DEPTH_SHARE = 0.2    # of the box's pixels
CENTER_WINDOW_SHARE = 0.03     # half-size of the centre window, share of the image width
FULL_DEPTH_SHARE = 0.5         # depth confidence is full when this share of the box has valid depth
INK_CROP_HEIGHT_PX = 48        # the box is rectified at least this tall to measure its text's height
EXTEND_SHARE = 0.3             # ... with this share of its height added above and below (a box may be tight)
MIN_INK_CONTRAST = 20.0        # grey levels between ink and sign below which there is no text to measure
MAX_STRIPS = 12
STRIP_HALF_WIDTH_PX = 2.0      # columns either side of a strip's centre searched for the sign's edges
TEXT_GAP_SHARE = 0.15          # rows next to the text (its anti-aliasing) are not searched, share of its height
MIN_EDGE_STEP = 12.0           # grey-level step per row below which there is no sign edge
EDGE_SHARE = 0.5               # steps at least this share of the strongest count as the sign's edge
MIN_HEIGHT_SIGMA_PX = 0.5      # a strip's ink height is not measured better than this


class MeasureError(ValueError):
    """The sign was found but cannot be measured (no depth on it, no facade around it)."""


@dataclass(frozen=True)
class Measurement:
    observation: PoiObservation
    confidence: float
    normal_method: str  # how the facade normal was found: fit (from depth), estimator, vanishing (its lines)
    normal_confidence: float
    details: dict = field(default_factory=dict)  # diagnostics for evaluations and logs, not read by the agent
    scale_cue: str = "depth map"  # where the z-depth's scale came from: a depth map, or a geometric source's cue


def bearing_rad(u: float, intrinsics: Intrinsics) -> float:
    return math.atan2(-(u - intrinsics.cx) / intrinsics.fx, 1.0)


def _valid(values: np.ndarray) -> np.ndarray:
    values = values.astype(np.float64)
    return values[np.isfinite(values) & (values > 0)]


def poi_depth(depth_m: np.ndarray, quad: np.ndarray) -> tuple[float, float, float]:
    """Median valid z-depth inside the quad, the valid share of its pixels, the relative robust spread."""
    mask = np.zeros(depth_m.shape, np.uint8)
    cv2.fillPoly(mask, [np.round(quad).astype(np.int32)], 1)
    inside = depth_m[mask.astype(bool)]
    valid = _valid(inside)
    if len(valid) < max(MIN_VALID_DEPTH_PX, MIN_VALID_DEPTH_SHARE * len(inside)):
        raise MeasureError(f"no depth on the sign: {len(valid)} of {len(inside)} pixels have a valid depth")
    median = float(np.median(valid))
    spread = 1.4826 * float(np.median(np.abs(valid - median))) / median
    return median, len(valid) / len(inside), spread


def depth_from_facade(depth_m: np.ndarray, intrinsics: Intrinsics, quad: np.ndarray,
                      u: float) -> tuple[NormalEstimate, float]:
    """The facade line fitted to the depth beside the sign, and the z-depth where the ray through column `u` meets
    it (a sign sits flat on its facade). Raises FacadeError when there is no line or the ray runs along it."""
    points = facade_points(depth_m, intrinsics, quad)
    facade = fit_facade_normal(points, (1.0, -(u - intrinsics.cx) / intrinsics.fx), sign_depth_known=False)
    facing = float(np.dot(facade.normal, (1.0, -(u - intrinsics.cx) / intrinsics.fx)))
    if facing > -1e-3:
        raise FacadeError("the sign's ray runs along the facade fitted beside it")
    return facade, -facade.distance_m / facing


def center_depth(depth_m: np.ndarray) -> float | None:
    h, w = depth_m.shape
    r = max(2, int(round(CENTER_WINDOW_SHARE * w)))
    valid = _valid(depth_m[h // 2 - r:h // 2 + r + 1, w // 2 - r:w // 2 + r + 1])
    return float(np.median(valid)) if len(valid) >= MIN_VALID_DEPTH_PX else None


def text_extents(image: np.ndarray, quad: np.ndarray) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """The text's ink across the box: per vertical strip of the rectified box, (position along the box in [0, 1],
    top point, bottom point), the points in image pixels. Empty when no ink is found.

    The box, grown above and below, is rectified and split into strips; Otsu on its middle rows gives the two grey levels (sign and ink),
    and each pixel a coverage in [0, 1] between them. In each strip the text runs from its most inked middle row
    while rows stay at least half covered, so what lies beyond a gap (the sign's edge, the facade) is not taken
    for text; its edges are placed to sub-pixel precision by the coverage they hold (an anti-aliased edge row half
    covered is half a row). Which level is ink is decided by the result: the sign's background, taken for ink,
    spans at least the text's height, so the reading with the smaller extents is the ink."""
    tl, tr, br, bl = quad.astype(np.float64)
    grown = np.array([tl + (tl - bl) * EXTEND_SHARE, tr + (tr - br) * EXTEND_SHARE,
                      br + (br - tr) * EXTEND_SHARE, bl + (bl - tl) * EXTEND_SHARE], np.float32)
    edge = max(np.linalg.norm(bl - tl), np.linalg.norm(br - tr))
    length = max(np.linalg.norm(tr - tl), np.linalg.norm(br - bl))
    k = max(1.0, INK_CROP_HEIGHT_PX / max(edge, 1.0))
    box_rows = k * edge
    ch, cw = max(8, int(round(box_rows * (1 + 2 * EXTEND_SHARE)))), max(8, int(round(k * length)))
    rect = np.array([[0, 0], [cw, 0], [cw, ch], [0, ch]], np.float32)
    to_crop = cv2.getPerspectiveTransform(grown, rect)
    crop = cv2.warpPerspective(image, to_crop, (cw, ch), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    gray = cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY).astype(np.float32)
    middle_rows = (int(ch / 2 - box_rows / 4), int(np.ceil(ch / 2 + box_rows / 4)))
    middle = gray[middle_rows[0]:middle_rows[1]]
    threshold, _ = cv2.threshold(middle.astype(np.uint8), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    dark, bright = middle[middle <= threshold], middle[middle > threshold]
    if len(dark) == 0 or len(bright) == 0 or bright.mean() - dark.mean() < MIN_INK_CONTRAST:
        return []
    coverage = np.clip((gray - dark.mean()) / (bright.mean() - dark.mean()), 0.0, 1.0)
    n = int(np.clip(round(length / edge), 2, MAX_STRIPS))
    strips = np.linspace(0, cw, n + 1).round().astype(int)
    readings = [_strip_extents(coverage, strips, middle_rows), _strip_extents(1.0 - coverage, strips, middle_rows)]
    readings = [r for r in readings if len(r) >= max(1, n // 3)]
    if not readings:
        return []
    extents = min(readings, key=lambda r: float(np.median([bottom - top for _, top, bottom in r])))
    ends = np.array([[[u, top], [u, bottom]] for u, top, bottom in extents], np.float32).reshape(1, -1, 2)
    ends = cv2.perspectiveTransform(ends, np.linalg.inv(to_crop)).reshape(-1, 2, 2)
    return [(u / cw, e[0], e[1]) for (u, _, _), e in zip(extents, ends)]


def text_edge_heights(image: np.ndarray, quad: np.ndarray) -> tuple[float, float] | None:
    """Height in image pixels of the text's ink at the quad's left and right ends, or None when no ink is found:
    a line through the strips' heights along the box (on a plane the image height varies linearly along it)."""
    return _edge_heights(text_extents(image, quad))


def _edge_heights(extents: list[tuple[float, np.ndarray, np.ndarray]]) -> tuple[float, float] | None:
    if not extents:
        return None
    along = [a for a, _, _ in extents]
    heights = [float(np.linalg.norm(bottom - top)) for _, top, bottom in extents]
    if len(heights) == 1:
        return heights[0], heights[0]
    slope, intercept = np.polyfit(along, heights, 1)
    return float(max(intercept, 0.5)), float(max(intercept + slope, 0.5))


def sign_to_text_ratio(template: np.ndarray, text_quad: np.ndarray) -> float | None:
    """A template's sign height over its text height, or None when unknown.

    Both are taken as `measure_poi` takes the text's in a view (`_edge_heights`: a line through the strips'
    heights along the box, at its middle), so the text's part of the ratio is the same statistic as the one it
    scales: a text whose strips differ (a capital, an i's dot, the gap between two words) does not weigh one way
    in the template and another in the view (a median of per-strip ratios here and a line there differed by 13 %
    on mixed-case signs). Above and below the text, in each strip's columns, the sign's edge is the outermost
    strong horizontal edge (the change from the sign, or its border, to what is around it); where there is none
    the template's own edge is the sign's (a template cropped exactly to the sign, as lettering without a board is;
    a border cut by the crop's edge is then not counted, so a board's template wants a few pixels of surround)."""
    gray = cv2.cvtColor(template, cv2.COLOR_BGR2GRAY).astype(np.float32)
    h, w = gray.shape
    step = np.abs(np.diff(gray, axis=0))  # step[i]: between rows i and i + 1
    text = text_extents(template, text_quad)
    sign = []
    for along, top, bottom in text:
        text_h = float(bottom[1] - top[1])
        x0 = int(np.clip(round(top[0] - STRIP_HALF_WIDTH_PX), 0, w - 1))
        x1 = int(np.clip(round(top[0] + STRIP_HALF_WIDTH_PX) + 1, x0 + 1, w))
        profile = step[:, x0:x1].mean(axis=1)
        gap = max(1, int(round(TEXT_GAP_SHARE * text_h)))
        above = profile[:max(0, int(np.floor(top[1])) - gap)]
        below_start = min(h - 1, int(np.ceil(bottom[1])) + gap)
        below = profile[below_start:]
        sign_top = _outermost_edge(above, from_end=False)
        sign_top = 0.0 if sign_top is None else sign_top + 1.0
        sign_bottom = _outermost_edge(below, from_end=True)
        sign_bottom = float(h) if sign_bottom is None else below_start + sign_bottom + 1.0
        if text_h > 0 and sign_bottom - sign_top > text_h:
            sign.append((along, np.array([top[0], sign_top]), np.array([top[0], sign_bottom])))
    if not sign:
        return None
    return float(np.mean(_edge_heights(sign)) / np.mean(_edge_heights(text)))


def _outermost_edge(profile: np.ndarray, from_end: bool) -> int | None:
    """Index of the strong step farthest from the text (the start of `profile` above it, the end below it)."""
    if len(profile) == 0 or profile.max() < MIN_EDGE_STEP:
        return None
    strong = np.flatnonzero(profile >= EDGE_SHARE * profile.max())
    return int(strong[-1] if from_end else strong[0])


def _strip_extents(ink: np.ndarray, strips: np.ndarray,
                   middle_rows: tuple[int, int]) -> list[tuple[float, float, float]]:
    """(centre column, top edge, bottom edge) in crop rows of the text through each strip, from the ink coverage
    (a row's value is the strip's most covered pixel in it), grown from the most inked of the middle rows."""
    ch = ink.shape[0]
    out = []
    for a, b in zip(strips[:-1], strips[1:]):
        p = ink[:, a:b].max(axis=1)
        seed = middle_rows[0] + int(np.argmax(p[middle_rows[0]:middle_rows[1]]))
        if p[seed] < 0.5:
            continue  # a gap between words
        top, bottom = seed, seed
        while top > 0 and p[top - 1] >= 0.5:
            top -= 1
        while bottom < ch - 1 and p[bottom + 1] >= 0.5:
            bottom += 1
        if top < 2 or bottom > ch - 3:
            continue  # runs into the crop's border: ink and background not separated here
        # a step edge at e within a row leaves that row covered by the part beyond e: sum the coverage around it
        top_edge = top + 1 - float(p[top - 2:top + 1].sum())
        bottom_edge = bottom + float(p[bottom:bottom + 3].sum())
        out.append(((a + b) / 2.0, top_edge, bottom_edge))
    return out


def perspective_centre_column(quad: np.ndarray, left_px: float, right_px: float) -> float:
    """Image column of the centre of a sign whose left and right edges (at the quad's ends) are `left_px` and
    `right_px` tall: where the diagonals of that trapezoid cross, x_l + (x_r - x_l) h_l / (h_l + h_r). The middle
    of the quad is not the centre's image when one end is nearer than the other."""
    x_left, x_right = float(quad[[0, 3], 0].mean()), float(quad[[1, 2], 0].mean())
    return x_left + (x_right - x_left) * left_px / (left_px + right_px)


def sign_image(image: np.ndarray, quad: np.ndarray, sign_to_text: float | None = None) -> SignImage:
    """What a sign-geometry source is given of the sign in `quad` (see SignImage)."""
    extents = text_extents(image, quad)
    edges, edge_source = _edges_or_box(extents, quad)
    return _sign_image(quad, extents, edges, edge_source, sign_to_text)


def _edges_or_box(extents: list, quad: np.ndarray) -> tuple[tuple[float, float], str]:
    edges = _edge_heights(extents)
    if edges is None:
        return (float(np.linalg.norm(quad[3] - quad[0])), float(np.linalg.norm(quad[2] - quad[1]))), "box"
    return edges, "ink"


def _sign_image(quad: np.ndarray, extents: list, edges: tuple[float, float], edge_source: str,
                sign_to_text: float | None) -> SignImage:
    """The height at the centre column: on a plane the image height is linear in the column, so where the
    diagonals cross it is the harmonic mean of the two ends' heights. Its error: the strips' scatter about their
    line, over the root of their number."""
    ratio = sign_to_text or 1.0
    centre = 2.0 * edges[0] * edges[1] / (edges[0] + edges[1])
    heights = np.array([float(np.linalg.norm(bottom - top)) for _, top, bottom in extents])
    if len(heights) > 2:
        along = np.array([a for a, _, _ in extents])
        scatter = float(np.std(heights - np.polyval(np.polyfit(along, heights, 1), along), ddof=2))
        sigma = max(MIN_HEIGHT_SIGMA_PX, scatter) / math.sqrt(len(heights))
    else:  # no line to scatter about: one strip's precision, or the box's whole margin
        sigma = MIN_HEIGHT_SIGMA_PX if edge_source == "ink" else centre / 2.0
    tops = np.array([top for _, top, _ in extents], np.float64).reshape(-1, 2)
    bases = np.array([bottom for _, _, bottom in extents], np.float64).reshape(-1, 2)
    return SignImage(quad, perspective_centre_column(quad, *edges), centre * ratio, sigma * ratio,
                     sign_to_text is not None and edge_source == "ink", tops, bases)


def measure_poi(image: np.ndarray, depth_m: np.ndarray | None, intrinsics: Intrinsics, quad: np.ndarray,
                normals: np.ndarray | None = None, sign_to_text: float | None = None,
                geometry: Callable[[SignImage], SignGeometry] | None = None,
                vanishing: Callable[[SignImage], NormalEstimate] | None = None) -> Measurement:
    """The PoiObservation of the sign in `quad`, with a confidence in [0, 1]. With `geometry` (a sign-geometry
    source's measurement of this frame) the z-depth and normal come from it and `depth_m` is not read. With
    `vanishing` (the facade's normal from its lines in this frame), a normal fitted to depth is replaced by that
    one where it is the surer (a textureless wall gives stereo little to fit; its lines stay straight). Raises
    MeasureError (a reason for a person) when it cannot be measured."""
    extents = text_extents(image, quad)
    edges, edge_source = _edges_or_box(extents, quad)
    if geometry is not None:
        return _measure_geometry(image, intrinsics, _sign_image(quad, extents, edges, edge_source, sign_to_text),
                                 geometry, normals, edges, edge_source, sign_to_text)
    u = perspective_centre_column(quad, *edges)
    beside = None  # the facade fit beside the sign, when the sign's own depth was too thin
    try:
        z, valid_share, spread = poi_depth(depth_m, quad)
        depth_source, depth_confidence = "sign", min(1.0, valid_share / FULL_DEPTH_SHARE)
    except MeasureError as no_depth:
        try:
            beside, z = depth_from_facade(depth_m, intrinsics, quad, u)
        except FacadeError as exc:
            raise MeasureError(f"{no_depth}, and none beside it: {exc}") from None
        valid_share, spread = 0.0, beside.residual_m / z
        depth_source, depth_confidence = "facade", beside.confidence
    bearing = bearing_rad(u, intrinsics)
    poi_xy = (z, -(u - intrinsics.cx) / intrinsics.fx * z)
    try:
        if normals is not None:
            facade = normal_from_estimate(normals, quad, poi_xy)
        else:  # the same points give the same fit: the one that gave the depth is the normal too
            facade = beside or fit_facade_normal(facade_points(depth_m, intrinsics, quad), poi_xy)
    except FacadeError as exc:
        raise MeasureError(f"no facade normal: {exc}") from None
    fitted = facade
    if vanishing is not None and normals is None:
        try:
            lines = vanishing(_sign_image(quad, extents, edges, edge_source, sign_to_text))
        except ValueError:  # too few lines: the fit stands
            lines = None
        if lines is not None and lines.confidence > facade.confidence:
            facade = lines
    sign_height = (edges[0] + edges[1]) / 2.0 * (sign_to_text or 1.0)
    try:
        observation = PoiObservation(bearing=bearing, z_depth=z, normal=facade.normal,
                                     height_ratio=sign_height / image.shape[0], center_z_depth=center_depth(depth_m))
    except ValueError as exc:
        raise MeasureError(f"inconsistent measurement: {exc}") from None
    details = {"depth_source": depth_source, "depth_valid_share": valid_share, "depth_spread": spread,
               "normal_method": facade.method, "normal_confidence": facade.confidence, "normal_points": facade.points,
               "normal_inlier_share": facade.inlier_share, "text_edges_px": edges, "text_height_source": edge_source,
               "sign_to_text": sign_to_text, "centre_column_px": u}
    if facade is not fitted:
        details["fitted_normal_confidence"] = fitted.confidence
    return Measurement(observation, float(np.clip(depth_confidence * facade.confidence, 0.0, 1.0)), facade.method,
                       facade.confidence, details)


def _measure_geometry(image: np.ndarray, intrinsics: Intrinsics, sign: SignImage,
                      geometry: Callable[[SignImage], SignGeometry], normals: np.ndarray | None,
                      edges: tuple[float, float], edge_source: str, sign_to_text: float | None) -> Measurement:
    """measure_poi with the z-depth and normal from a sign-geometry source (a normal estimator, when there is one,
    still gives the normal)."""
    try:
        g = geometry(sign)
    except ValueError as exc:
        raise MeasureError(f"no geometry: {exc}") from None
    u = sign.centre_column_px
    poi_xy = (g.z_depth_m, -(u - intrinsics.cx) / intrinsics.fx * g.z_depth_m)
    try:
        facade = normal_from_estimate(normals, sign.quad, poi_xy) if normals is not None else g.normal
    except FacadeError as exc:
        raise MeasureError(f"no facade normal: {exc}") from None
    sign_height = (edges[0] + edges[1]) / 2.0 * (sign_to_text or 1.0)
    try:
        observation = PoiObservation(bearing=bearing_rad(u, intrinsics), z_depth=g.z_depth_m, normal=facade.normal,
                                     height_ratio=sign_height / image.shape[0], center_z_depth=g.center_z_depth_m)
    except ValueError as exc:
        raise MeasureError(f"inconsistent measurement: {exc}") from None
    details = {"depth_source": "geometric", "normal_method": facade.method, "normal_confidence": facade.confidence,
               "normal_points": facade.points, "normal_inlier_share": facade.inlier_share, "text_edges_px": edges,
               "text_height_source": edge_source, "sign_to_text": sign_to_text, "centre_column_px": u, **g.details}
    return Measurement(observation, float(np.clip(g.depth_confidence * facade.confidence, 0.0, 1.0)), facade.method,
                       facade.confidence, details, g.scale_cue)
