"""Top-down map of a simulated street, with generic overlays for poses, paths and fields of view.

The map is drawn with x to the right and y up (north-up for the world frame). `draw()` gives the base picture;
the overlay helpers draw into any copy of it, so a run can show planned and driven paths, true and odometry
poses, the optimal viewpoint and what the camera saw. Labels never cover one another: each takes the nearest free
place around where it belongs (with a leader line when moved), among the labels drawn since the last `draw()`.
"""

from __future__ import annotations

import math
from typing import Iterable, Sequence

import cv2
import numpy as np

from mocks.world import World

Colour = tuple[int, int, int]

BACKGROUND: Colour = (226, 228, 230)
PAVERS: Colour = (206, 212, 218)
WALKABLE: Colour = (205, 232, 205)
FACADE: Colour = (60, 60, 60)
SIGN: Colour = (200, 120, 40)
POI: Colour = (30, 30, 220)
TRUNK: Colour = (40, 70, 110)
CANOPY: Colour = (80, 160, 90)
OCCLUDER: Colour = (120, 120, 130)
NODE: Colour = (120, 140, 120)
FONT = cv2.FONT_HERSHEY_SIMPLEX
# A street spread over kilometres is drawn with fewer pixels a metre, so that its picture stays this large.
MAX_SIDE_PX = 2000
MIN_MARGIN_PX = 10  # around everything, however few pixels a metre
LABEL_GAP_PX = 2
DASH_PX, GAP_PX = 6, 10  # a dash's round caps add about its thickness to it
SCALE_BAR_M = [m * 10.0 ** e for e in range(-2, 5) for m in (1, 2, 5)]  # the lengths a scale bar may have

Box = tuple[int, int, int, int]  # x0, y0, x1, y1 (exclusive), map pixels


class LabelPlacer:
    """Greedy label placement: a label takes the first free box among its preferred one and the boxes around it,
    nearest first (up to three label sizes away). Free: inside the picture, clear of every label placed before and of
    every reserved box (markers, the scale bar)."""

    def __init__(self, width: int, height: int) -> None:
        self.width, self.height = width, height
        self.taken: list[Box] = []
        self.labels: list[Box] = []

    def reserve(self, box: Box) -> None:
        self.taken.append(box)

    def place(self, box: Box) -> Box:
        """The box the label goes in (the preferred one when nothing around it is free), now taken."""
        x0, y0, x1, y1 = box
        w, h = x1 - x0 + LABEL_GAP_PX, y1 - y0 + LABEL_GAP_PX
        shifts = sorted(((dx * w, dy * h) for dy in range(-3, 4) for dx in range(-3, 4)), key=lambda d: math.hypot(*d))
        tried = [(x0 + sx, y0 + sy, x1 + sx, y1 + sy) for sx, sy in shifts]
        chosen = next((b for b in tried if self._free(b)), box)
        self.taken.append(chosen)
        self.labels.append(chosen)
        return chosen

    def _free(self, box: Box) -> bool:
        x0, y0, x1, y1 = box
        inside = x0 >= 0 and y0 >= 0 and x1 <= self.width and y1 <= self.height
        return inside and not any(overlap(box, b) for b in self.taken)


def overlap(a: Box, b: Box) -> bool:
    """Whether two boxes share pixels."""
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


class MapView:
    """Draws `world` at `px_per_m` pixels per metre, with a margin around everything in it."""

    def __init__(self, world: World, px_per_m: float = 20.0, margin_m: float = 2.0) -> None:
        """`px_per_m` at most: fewer where the picture's longer side would be more than MAX_SIDE_PX."""
        if not px_per_m > 0:
            raise ValueError(f"px_per_m must be positive, got {px_per_m}")
        self.world = world
        x0, y0, x1, y1 = world.bounds()
        extent_m = max(x1 - x0, y1 - y0)
        self.px_per_m = min(float(px_per_m), MAX_SIDE_PX / (extent_m + 2 * margin_m),
                            (MAX_SIDE_PX - 2 * MIN_MARGIN_PX) / extent_m)
        margin_m = max(margin_m, MIN_MARGIN_PX / self.px_per_m)
        self.x_min_m, self.y_max_m = x0 - margin_m, y1 + margin_m
        self.width = min(MAX_SIDE_PX, int(math.ceil((x1 - x0 + 2 * margin_m) * self.px_per_m)))
        self.height = min(MAX_SIDE_PX, int(math.ceil((y1 - y0 + 2 * margin_m) * self.px_per_m)))
        self.placer = LabelPlacer(self.width, self.height)

    def to_px(self, x_m: float, y_m: float) -> tuple[int, int]:
        """Map pixel (column, row) of a world point."""
        return (int(round((x_m - self.x_min_m) * self.px_per_m)), int(round((self.y_max_m - y_m) * self.px_per_m)))

    def _poly(self, points: Iterable[Sequence[float]]) -> np.ndarray:
        return np.array([self.to_px(p[0], p[1]) for p in points], np.int32)

    def _scale(self, size_m: float) -> int:
        return max(1, int(round(size_m * self.px_per_m)))

    def draw(self) -> np.ndarray:
        """The base map: ground zones, walkable area, node grid, occluders, facades and signs with names."""
        w = self.world
        self.placer = LabelPlacer(self.width, self.height)
        metres, text = self._scale_bar_length()
        (tw, _), _ = cv2.getTextSize(text, FONT, 0.4, 1)  # the bar and its text, the axes above them: no labels
        self.placer.reserve((0, self.height - 92, max(10 + self._scale(metres) + 6 + tw, 50) + 2, self.height))
        img = np.full((self.height, self.width, 3), BACKGROUND, np.uint8)
        for z in w.ground.zones:
            if z.texture != w.ground.texture:
                cv2.rectangle(img, self.to_px(z.x_min_m, z.y_max_m), self.to_px(z.x_max_m, z.y_min_m), PAVERS, -1)
        walkable = self._poly(w.walkable_area)
        cv2.fillPoly(img, [walkable], WALKABLE)
        cv2.polylines(img, [walkable], True, (90, 150, 90), 1, cv2.LINE_AA)
        for x, y in w.start_nodes():
            cv2.circle(img, self.to_px(x, y), max(1, self._scale(0.06)), NODE, -1, cv2.LINE_AA)
        for o in w.occluders:
            colour = CANOPY if o.texture == "foliage" else TRUNK if o.texture == "bark" else OCCLUDER
            if o.shape == "cylinder":
                assert o.radius_m is not None
                filled = -1 if o.stands_on_ground else 1  # raised canopies as outlines: the ground under is free
                cv2.circle(img, self.to_px(*o.center), self._scale(o.radius_m), colour, filled, cv2.LINE_AA)
            else:
                cv2.fillPoly(img, [self._poly(o.box_corners())], colour, cv2.LINE_AA)
        for f in w.facades:
            cv2.line(img, self.to_px(*f.start), self.to_px(*f.end), FACADE, max(2, self._scale(0.12)), cv2.LINE_AA)
            mid = (np.array(f.start) + np.array(f.end)) / 2
            tick = mid + 0.4 * f.normal
            cv2.line(img, self.to_px(*mid), self.to_px(*tick), FACADE, 1, cv2.LINE_AA)
        for s in w.all_signs():
            colour = POI if s.is_poi else SIGN
            a = np.array([s.x_m, s.y_m]) - s.width_m / 2 * s.right
            b = np.array([s.x_m, s.y_m]) + s.width_m / 2 * s.right
            cv2.line(img, self.to_px(*a), self.to_px(*b), colour, max(3, self._scale(0.25)), cv2.LINE_AA)
            # labels go behind the facade, where nothing else is drawn
            u, v = self.to_px(*(np.array([s.x_m, s.y_m]) - (1.0 if s.is_poi else 0.6) * s.normal))
            self._label(img, s.name if s.is_poi else s.text, self.to_px(s.x_m, s.y_m), colour,
                        0.45 if s.is_poi else 0.35, centre=(u, v))
        self._scale_bar(img)
        return img

    def _label(self, img: np.ndarray, text: str, point: tuple[int, int], colour: Colour, scale: float, *,
               offset: tuple[int, int] = (6, -6), centre: tuple[int, int] | None = None) -> None:
        """`text` naming the map point `point`: its baseline starts at `point` + `offset`, or it is centred on
        `centre`; where that is taken, at the nearest free place, with a leader line to the point."""
        (tw, th), base = cv2.getTextSize(text, FONT, scale, 1)
        x0, y0 = (point[0] + offset[0], point[1] + offset[1] - th) if centre is None else (
            centre[0] - tw // 2, centre[1] - th // 2)
        wanted = (x0, y0, x0 + tw, y0 + th + base)
        box = self.placer.place(wanted)
        if box != wanted:
            nearest = (min(max(point[0], box[0]), box[2] - 1), min(max(point[1], box[1]), box[3] - 1))
            cv2.line(img, point, nearest, colour, 1, cv2.LINE_AA)
        cv2.putText(img, text, (box[0], box[1] + th), FONT, scale, colour, 1, cv2.LINE_AA)

    def _scale_bar_length(self) -> tuple[float, str]:
        """A round length (1, 2 or 5 times a power of ten metres) at most 120 px long, and how it reads."""
        metres = max([m for m in SCALE_BAR_M if m * self.px_per_m <= 120], default=SCALE_BAR_M[0])
        return metres, f"{metres / 1000:g} km" if metres >= 1000 else f"{metres:g} m"

    def _scale_bar(self, img: np.ndarray) -> None:
        """The scale bar and the axes, bottom left (kept free of labels by `draw`)."""
        metres, text = self._scale_bar_length()
        length = self._scale(metres)
        x0, y0 = 10, self.height - 12
        cv2.line(img, (x0, y0), (x0 + length, y0), (0, 0, 0), 2)
        cv2.putText(img, text, (x0 + length + 6, y0 + 4), FONT, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        ax = (x0, y0 - 40)
        cv2.arrowedLine(img, ax, (ax[0] + 25, ax[1]), (0, 0, 0), 1, cv2.LINE_AA, tipLength=0.3)
        cv2.arrowedLine(img, ax, (ax[0], ax[1] - 25), (0, 0, 0), 1, cv2.LINE_AA, tipLength=0.3)
        cv2.putText(img, "x", (ax[0] + 28, ax[1] + 4), FONT, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(img, "y", (ax[0] - 4, ax[1] - 28), FONT, 0.4, (0, 0, 0), 1, cv2.LINE_AA)

    # -- overlays (draw into `img` in place and return it) --------------------------------------------------------

    def draw_pose(self, img: np.ndarray, x_m: float, y_m: float, yaw_rad: float, color: Colour,
                  label: str | None = None) -> np.ndarray:
        """A dot with an arrow along the heading, optionally labelled."""
        (u, v), tip = self.to_px(x_m, y_m), self.to_px(x_m + 0.8 * math.cos(yaw_rad), y_m + 0.8 * math.sin(yaw_rad))
        r = max(3, self._scale(0.15))
        cv2.circle(img, (u, v), r, color, -1, cv2.LINE_AA)
        cv2.arrowedLine(img, (u, v), tip, color, 2, cv2.LINE_AA, tipLength=0.35)
        self.placer.reserve((min(u - r, tip[0] - 2), min(v - r, tip[1] - 2), max(u + r, tip[0] + 2) + 1,
                                  max(v + r, tip[1] + 2) + 1))  # no label on the marker
        if label:
            self._label(img, label, (u, v), color, 0.4)
        return img

    def draw_cross(self, img: np.ndarray, x_m: float, y_m: float, color: Colour,
                   label: str | None = None) -> np.ndarray:
        """An X marking a place (a collision), optionally labelled."""
        u, v = self.to_px(x_m, y_m)
        r = max(4, self._scale(0.3))
        cv2.line(img, (u - r, v - r), (u + r, v + r), color, 2, cv2.LINE_AA)
        cv2.line(img, (u - r, v + r), (u + r, v - r), color, 2, cv2.LINE_AA)
        self.placer.reserve((u - r - 1, v - r - 1, u + r + 2, v + r + 2))  # no label on the marker
        if label:
            self._label(img, label, (u, v), color, 0.4, offset=(r + 3, 4))
        return img

    def draw_path(self, img: np.ndarray, points: Iterable[Sequence[float]], color: Colour,
                  thickness: int = 2, dashed: bool = False) -> np.ndarray:
        """A polyline through (x_m, y_m) points; `dashed` lets a path drawn over another show that one too."""
        poly = self._poly(points)
        if len(poly) >= 2 and dashed:
            _dashed_polyline(img, poly, color, thickness)
        elif len(poly) >= 2:
            cv2.polylines(img, [poly], False, color, thickness, cv2.LINE_AA)
        return img

    def draw_fov(self, img: np.ndarray, x_m: float, y_m: float, yaw_rad: float, hfov_rad: float, range_m: float,
                 color: Colour, alpha: float = 0.25) -> np.ndarray:
        """The horizontal field of view as a translucent wedge out to `range_m`."""
        if not (0 < hfov_rad < 2 * math.pi and range_m > 0):
            raise ValueError(f"field of view needs 0 < hfov_rad < 2 pi and range_m > 0, got {hfov_rad}, {range_m}")
        angles = np.linspace(yaw_rad - hfov_rad / 2, yaw_rad + hfov_rad / 2, 24)
        wedge = [(x_m, y_m)] + [(x_m + range_m * math.cos(a), y_m + range_m * math.sin(a)) for a in angles]
        poly = self._poly(wedge)
        layer = img.copy()
        cv2.fillPoly(layer, [poly], color, cv2.LINE_AA)
        cv2.addWeighted(layer, alpha, img, 1 - alpha, 0, dst=img)
        cv2.polylines(img, [poly], True, color, 1, cv2.LINE_AA)
        return img


def _dashed_polyline(img: np.ndarray, poly: np.ndarray, color: Colour, thickness: int) -> None:
    """Dashes DASH_PX long, GAP_PX apart, along a polyline of map pixels, the pattern running on at corners."""
    steps = np.diff(poly, axis=0).astype(float)
    ends = np.concatenate([[0.0], np.cumsum(np.hypot(steps[:, 0], steps[:, 1]))])  # distance at each point
    for start in np.arange(0.0, ends[-1], DASH_PX + GAP_PX):
        a, b = (_along(poly, ends, d) for d in (start, min(start + DASH_PX, ends[-1])))
        cv2.line(img, a, b, color, thickness, cv2.LINE_AA)


def _along(poly: np.ndarray, ends: np.ndarray, distance: float) -> tuple[int, int]:
    """The pixel `distance` pixels along the polyline `poly`."""
    i = min(int(np.searchsorted(ends, distance, side="right")) - 1, len(poly) - 2)
    share = (distance - ends[i]) / max(ends[i + 1] - ends[i], 1e-9)
    x, y = poly[i] + share * (poly[i + 1] - poly[i])
    return int(round(x)), int(round(y))
