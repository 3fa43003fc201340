"""Top-down map of a simulated street, with generic overlays for poses, paths and fields of view.

The map is drawn with x to the right and y up (north-up for the world frame). `draw()` gives the base picture;
the overlay helpers draw into any copy of it, so a run can show planned and driven paths, true and odometry
poses, the optimal viewpoint and what the camera saw.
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


class MapView:
    """Draws `world` at `px_per_m` pixels per metre, with a margin around everything in it."""

    def __init__(self, world: World, px_per_m: float = 20.0, margin_m: float = 2.0) -> None:
        if not px_per_m > 0:
            raise ValueError(f"px_per_m must be positive, got {px_per_m}")
        self.world = world
        self.px_per_m = float(px_per_m)
        x0, y0, x1, y1 = world.bounds()
        self.x_min_m, self.y_max_m = x0 - margin_m, y1 + margin_m
        self.width = int(math.ceil((x1 - x0 + 2 * margin_m) * px_per_m))
        self.height = int(math.ceil((y1 - y0 + 2 * margin_m) * px_per_m))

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
            anchor = np.array([s.x_m, s.y_m]) - (1.0 if s.is_poi else 0.6) * s.normal
            self._label(img, s.name if s.is_poi else s.text, anchor, colour, 0.45 if s.is_poi else 0.35)
        self._scale_bar(img)
        return img

    def _label(self, img: np.ndarray, text: str, at_m: np.ndarray, colour: Colour, scale: float) -> None:
        (tw, th), _ = cv2.getTextSize(text, FONT, scale, 1)
        u, v = self.to_px(*at_m)
        cv2.putText(img, text, (u - tw // 2, v + th // 2), FONT, scale, colour, 1, cv2.LINE_AA)

    def _scale_bar(self, img: np.ndarray) -> None:
        length = self._scale(5.0)
        x0, y0 = 10, self.height - 12
        cv2.line(img, (x0, y0), (x0 + length, y0), (0, 0, 0), 2)
        cv2.putText(img, "5 m", (x0 + length + 6, y0 + 4), FONT, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        ax = (x0, y0 - 40)
        cv2.arrowedLine(img, ax, (ax[0] + 25, ax[1]), (0, 0, 0), 1, cv2.LINE_AA, tipLength=0.3)
        cv2.arrowedLine(img, ax, (ax[0], ax[1] - 25), (0, 0, 0), 1, cv2.LINE_AA, tipLength=0.3)
        cv2.putText(img, "x", (ax[0] + 28, ax[1] + 4), FONT, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(img, "y", (ax[0] - 4, ax[1] - 28), FONT, 0.4, (0, 0, 0), 1, cv2.LINE_AA)

    # -- overlays (draw into `img` in place and return it) --------------------------------------------------------

    def draw_pose(self, img: np.ndarray, x_m: float, y_m: float, yaw_rad: float, color: Colour,
                  label: str | None = None) -> np.ndarray:
        """A dot with an arrow along the heading, optionally labelled."""
        tip = (x_m + 0.8 * math.cos(yaw_rad), y_m + 0.8 * math.sin(yaw_rad))
        cv2.circle(img, self.to_px(x_m, y_m), max(3, self._scale(0.15)), color, -1, cv2.LINE_AA)
        cv2.arrowedLine(img, self.to_px(x_m, y_m), self.to_px(*tip), color, 2, cv2.LINE_AA, tipLength=0.35)
        if label:
            u, v = self.to_px(x_m, y_m)
            cv2.putText(img, label, (u + 6, v - 6), FONT, 0.4, color, 1, cv2.LINE_AA)
        return img

    def draw_cross(self, img: np.ndarray, x_m: float, y_m: float, color: Colour,
                   label: str | None = None) -> np.ndarray:
        """An X marking a place (a collision), optionally labelled."""
        u, v = self.to_px(x_m, y_m)
        r = max(4, self._scale(0.3))
        cv2.line(img, (u - r, v - r), (u + r, v + r), color, 2, cv2.LINE_AA)
        cv2.line(img, (u - r, v + r), (u + r, v - r), color, 2, cv2.LINE_AA)
        if label:
            cv2.putText(img, label, (u + r + 3, v + 4), FONT, 0.4, color, 1, cv2.LINE_AA)
        return img

    def draw_path(self, img: np.ndarray, points: Iterable[Sequence[float]], color: Colour,
                  thickness: int = 2) -> np.ndarray:
        """A polyline through (x_m, y_m) points."""
        poly = self._poly(points)
        if len(poly) >= 2:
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
