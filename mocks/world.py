"""The simulated street: a world file (`configs/worlds/*.yaml`) -> a typed, frozen, validated `World`.

World frame: x along the street, y across it, z up, yaw counter-clockwise from +x. Every surface except the ground is
vertical: facades are top-down segments, occluders are vertical cylinders or boxes, signs are rectangles on facades.
A facade's outward normal points to the RIGHT of its start -> end direction, so texture and sign text read left to
right for a viewer standing in front of it. The format is documented in docs/world-format.md.
"""

from __future__ import annotations

import difflib
import functools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal, Sequence

import numpy as np

from agent.kernel.config_error import MISSING, ConfigError, shown
from configs import ROBOT_CONFIG_KEYS
from agent.kernel.validation import build, check_kind, invalid, read_yaml, section, spec

FacadeTexture = Literal["brick", "plaster", "glass"]
GroundTexture = Literal["asphalt", "pavers"]
OccluderTexture = Literal["bark", "foliage", "metal", "van", "concrete"]
HersheyFont = Literal["FONT_HERSHEY_SIMPLEX", "FONT_HERSHEY_PLAIN", "FONT_HERSHEY_DUPLEX", "FONT_HERSHEY_COMPLEX",
                      "FONT_HERSHEY_TRIPLEX", "FONT_HERSHEY_COMPLEX_SMALL", "FONT_HERSHEY_SCRIPT_SIMPLEX",
                      "FONT_HERSHEY_SCRIPT_COMPLEX"]
# Every number in a world has a range, so that a typo (1e300, a 400-digit integer) is refused here rather than met
# by the renderer or the planner: a world is a street, within 10 km of its origin and at most 200 m high.
MAX_COORDINATE_M = 10_000.0
Coordinate = Annotated[float, spec(ge=-MAX_COORDINATE_M, le=MAX_COORDINATE_M,
                                   doc="metres from the world's origin: a street lies within 10 km of it")]
Channel = Annotated[int, spec(ge=0, le=255, doc="one colour channel, 0..255")]
Colour = tuple[Channel, Channel, Channel]  # blue, green, red
Point = tuple[Coordinate, Coordinate]
MAX_GRID_NODES = 10_000  # the shipped street has 308; each node is checked for being walkable as the file loads
# The renderer textures a facade in one piece, 96 px a metre, in an atlas 8192 px wide (mocks/renderer.py,
# mocks/textures.py): a longer front is several facades. The shipped street's longest is 68 m.
MAX_FACADE_LENGTH_M = 80.0
# The renderer keeps a 516 px band of ground texture per zone in the atlas (at most 32766 px tall, mocks/textures.py).
MAX_GROUND_ZONES = 32
# Where a sign's `font_file` given as a bare file name is looked for (recursively): the usual font folders.
FONT_DIRS = (Path("/usr/share/fonts"), Path("/usr/local/share/fonts"), Path.home() / ".local/share/fonts",
             Path.home() / ".fonts", Path("/Library/Fonts"))

_GEOMETRY_TOLERANCE_M = 1e-6


@section
class Facade:
    """A vertical wall from `start` to `end` (top view, 5 cm to 80 m apart), `height_m` tall, outward normal to the
    right."""

    name: str
    start: Point
    end: Point
    height_m: float = spec(gt=0, le=200)
    texture: FacadeTexture = "plaster"
    color_bgr: Colour | None = None
    shopfront: bool = True

    def __post_init__(self) -> None:
        if self.length_m < 0.05:
            raise invalid("", MISSING, f"facade {shown(self.name)}: start and end are {self.length_m:.3f} m apart "
                                       "(need >= 0.05 m)")
        if self.length_m > MAX_FACADE_LENGTH_M:
            raise invalid("", MISSING, f"facade {shown(self.name)} is {self.length_m:.1f} m long: the simulator draws "
                                       f"at most {MAX_FACADE_LENGTH_M:g} m (make it several facades)")

    @property
    def length_m(self) -> float:
        return math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1])

    @property
    def direction(self) -> np.ndarray:
        """Unit vector start -> end: a viewer in front of the facade sees it pointing to their right."""
        return (np.array(self.end, float) - np.array(self.start, float)) / self.length_m

    @property
    def normal(self) -> np.ndarray:
        """Unit outward normal (top view), the direction rotated by -90 degrees."""
        d = self.direction
        return np.array([d[1], -d[0]])


@section
class SignSpec:
    """A sign as written in the world file: a rectangle on a facade, with text."""

    name: str
    text: str
    facade: str
    along_m: float = spec(ge=0, le=MAX_FACADE_LENGTH_M,
                          doc="from the facade's start to the sign centre, along the facade")
    center_height_m: float = spec(gt=0, le=100, doc="height of the sign centre above the ground")
    width_m: float = spec(gt=0, le=50)
    height_m: float = spec(gt=0, le=20)
    background_bgr: Colour = (255, 255, 255)
    text_bgr: Colour = (0, 0, 0)
    font: HersheyFont = "FONT_HERSHEY_DUPLEX"
    bold: bool = False
    poi: bool = False
    font_file: str | None = spec(None, doc="a TrueType / OpenType font drawn instead of `font`: a path, or a file "
                                           "name found in the system's font folders")
    board: bool = spec(True, doc="false: no board and no border, the letters straight on the facade")

    def __post_init__(self) -> None:
        if self.font_file is not None and self.bold:
            raise invalid("bold", self.bold, f"sign {shown(self.name)}: bold does not apply to a font_file (name the "
                                             "file of a bold face)")


@dataclass(frozen=True)
class Sign:
    """A sign placed in the world. (x_m, y_m, z_m) is its centre on the facade; the normal points out of the facade."""

    name: str
    text: str
    is_poi: bool
    facade: str
    along_m: float
    width_m: float
    height_m: float
    x_m: float
    y_m: float
    z_m: float
    normal_yaw_rad: float
    background_bgr: Colour
    text_bgr: Colour
    font: HersheyFont
    bold: bool
    font_file: str | None = None  # absolute path of the font drawn instead of `font`
    board: bool = True

    def map_pose(self) -> tuple[float, float, float]:
        """(x_m, y_m, yaw_rad) of the sign centre, yaw = heading of the outward normal."""
        return self.x_m, self.y_m, self.normal_yaw_rad

    @property
    def normal(self) -> np.ndarray:
        return np.array([math.cos(self.normal_yaw_rad), math.sin(self.normal_yaw_rad)])

    @property
    def right(self) -> np.ndarray:
        """Unit vector along the facade to the right of a viewer facing the sign."""
        n = self.normal
        return np.array([-n[1], n[0]])

    def corners_world(self) -> np.ndarray:
        """4 x 3 corners (x, y, z) as seen from the front: top-left, top-right, bottom-right, bottom-left."""
        c = np.array([self.x_m, self.y_m])
        half_w, half_h = self.width_m / 2.0, self.height_m / 2.0
        left, right = c - half_w * self.right, c + half_w * self.right
        top, bottom = self.z_m + half_h, self.z_m - half_h
        return np.array([[*left, top], [*right, top], [*right, bottom], [*left, bottom]])


@section
class Occluder:
    """A vertical cylinder (`radius_m`) or box (`length_m` x `width_m`, turned by `yaw_deg`) between z_min and z_max.

    Occluders standing on the ground (z_min_m == 0) block driving; raised ones (tree canopies) do not.
    """

    name: str
    shape: Literal["cylinder", "box"]
    center: Point
    z_max_m: float = spec(gt=0, le=100)
    texture: OccluderTexture = "concrete"
    color_bgr: Colour | None = None
    z_min_m: float = spec(0.0, ge=0, le=100)
    radius_m: float | None = spec(None, gt=0, le=20)
    length_m: float | None = spec(None, gt=0, le=50)
    width_m: float | None = spec(None, gt=0, le=50)
    yaw_deg: float = spec(0.0, ge=-360, le=360)

    def __post_init__(self) -> None:
        name = shown(self.name)
        if self.z_max_m <= self.z_min_m:
            raise invalid("z_max_m", self.z_max_m, f"occluder {name}: must be above z_min_m {self.z_min_m:g}")
        if self.shape == "cylinder" and self.radius_m is None:
            raise invalid("radius_m", MISSING, f"occluder {name}: a cylinder needs radius_m")
        if self.shape == "box" and (self.length_m is None or self.width_m is None):
            raise invalid("", MISSING, f"occluder {name}: a box needs length_m and width_m")
        unused = ("length_m", "width_m") if self.shape == "cylinder" else ("radius_m",)
        given = [k for k in unused if getattr(self, k) is not None]
        if given:
            raise invalid(given[0], MISSING, f"occluder {name}: {', '.join(given)} does not apply to a {self.shape}")

    @property
    def stands_on_ground(self) -> bool:
        return self.z_min_m == 0.0

    def box_corners(self) -> np.ndarray:
        """4 x 2 footprint corners, counter-clockwise (so each edge's outward normal is on its right)."""
        assert self.length_m is not None and self.width_m is not None
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * [self.length_m / 2.0, self.width_m / 2.0]
        return np.array(self.center) + local @ np.array([[c, s], [-s, c]])

    def distances(self, points: np.ndarray) -> np.ndarray:
        """Distance of each top-view point (N x 2) to the footprint, 0 inside it."""
        rel = np.asarray(points, dtype=float) - np.array(self.center)
        if self.shape == "cylinder":
            assert self.radius_m is not None
            return np.maximum(np.linalg.norm(rel, axis=1) - self.radius_m, 0.0)
        assert self.length_m is not None and self.width_m is not None
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        local = rel @ np.array([[c, -s], [s, c]])  # into the box frame: the inverse of box_corners' rotation
        outside = np.maximum(np.abs(local) - [self.length_m / 2.0, self.width_m / 2.0], 0.0)
        return np.linalg.norm(outside, axis=1)

    def contains(self, x: float, y: float) -> bool:
        """Is (x, y) inside the footprint?"""
        if self.shape == "cylinder":
            assert self.radius_m is not None
            return math.hypot(x - self.center[0], y - self.center[1]) <= self.radius_m
        assert self.length_m is not None and self.width_m is not None
        # beyond the corners' circle it is outside: most points are, and box_corners() costs more than this
        if math.hypot(x - self.center[0], y - self.center[1]) > math.hypot(self.length_m, self.width_m) / 2 + 1e-6:
            return False
        return _inside_polygon(self.box_corners().tolist(), x, y)


@section
class GroundZone:
    """An axis-aligned rectangle of the ground with its own texture (e.g. a paved sidewalk)."""

    texture: GroundTexture
    x_min_m: Coordinate
    y_min_m: Coordinate
    x_max_m: Coordinate
    y_max_m: Coordinate

    def __post_init__(self) -> None:
        if self.x_max_m <= self.x_min_m or self.y_max_m <= self.y_min_m:
            raise invalid("", MISSING, "ground zone: x_max_m / y_max_m must be larger than x_min_m / y_min_m")


@section
class Ground:
    texture: GroundTexture = "asphalt"
    zones: tuple[GroundZone, ...] = ()

    def __post_init__(self) -> None:
        if len(self.zones) > MAX_GROUND_ZONES:
            raise invalid("zones", MISSING, f"{len(self.zones)} zones: expected at most {MAX_GROUND_ZONES}")


@section
class Lighting:
    """A sun baked into the textures: facades facing it are brighter."""

    sun_azimuth_deg: float = spec(225.0, ge=-360, le=360, doc="CCW from +x, the direction towards the sun")
    sun_elevation_deg: float = spec(45.0, ge=0, le=90)
    ambient: float = spec(0.6, ge=0, le=1, doc="share of light that does not depend on the facade's orientation")

    @property
    def sun_direction(self) -> np.ndarray:
        az, el = math.radians(self.sun_azimuth_deg), math.radians(self.sun_elevation_deg)
        return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


@section
class Sky:
    horizon_bgr: Colour = (236, 222, 208)
    zenith_bgr: Colour = (205, 150, 95)


@section
class StartGrid:
    """The grid of start nodes (the dataset's capture points) and the headings captured at each."""

    origin: Point
    spacing_m: float = spec(gt=0, le=100)
    count_x: int = spec(ge=1, le=MAX_GRID_NODES)
    count_y: int = spec(ge=1, le=MAX_GRID_NODES)
    heading_count: int = spec(12, ge=1, le=360)
    heading_step_deg: float = spec(30.0, gt=0, le=360)
    first_heading_deg: float = spec(0.0, ge=-360, le=360)

    def __post_init__(self) -> None:
        if self.count_x * self.count_y > MAX_GRID_NODES:
            raise invalid("", MISSING, f"count_x x count_y = {self.count_x * self.count_y} nodes: expected at most "
                                       f"{MAX_GRID_NODES}")

    def nodes(self) -> list[tuple[float, float]]:
        """All nodes, x index fastest."""
        ox, oy = self.origin
        return [(ox + ix * self.spacing_m, oy + iy * self.spacing_m)
                for iy in range(self.count_y) for ix in range(self.count_x)]

    def headings_rad(self) -> list[float]:
        return [math.radians(self.first_heading_deg + i * self.heading_step_deg) for i in range(self.heading_count)]


@section
class World:
    """The whole street. Build it with `load_world`; cross-references and geometry are checked on construction."""

    name: str
    facades: tuple[Facade, ...]
    walkable_area: tuple[Point, ...]
    start_grid: StartGrid
    signs: tuple[SignSpec, ...] = ()
    occluders: tuple[Occluder, ...] = ()
    ground: Ground = field(default_factory=Ground)
    lighting: Lighting = field(default_factory=Lighting)
    sky: Sky = field(default_factory=Sky)
    seed: int = spec(0, ge=0, le=2**32 - 1, doc="seed of the procedural textures")
    _placed: dict[str, Sign] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.facades:
            raise invalid("facades", MISSING, "expected at least one facade")
        _unique("facades", [f.name for f in self.facades])
        _unique("signs", [s.name for s in self.signs])
        _unique("occluders", [o.name for o in self.occluders])
        if len(self.walkable_area) < 3 or abs(_polygon_area(np.array(self.walkable_area))) < 1e-6:
            raise invalid("walkable_area", MISSING, "expected a polygon of at least 3 points enclosing a non-zero area")
        facades = {f.name: f for f in self.facades}
        placed = {}
        for i, s in enumerate(self.signs):
            placed[s.name] = _place_sign(s, facades, f"signs[{i}]")
        _check_no_overlap(self.signs)
        object.__setattr__(self, "_placed", placed)
        nodes = self.start_grid.nodes()
        # Calling walkable() for every node takes most of a world's load time: numpy first finds the few nodes
        # near an occluder, and only those are given to it (the margin is far above rounding at 10 km).
        points = np.array(nodes)
        near = np.zeros(len(nodes), bool)
        for o in self.occluders:
            if o.stands_on_ground:
                near |= o.distances(points) <= _GEOMETRY_TOLERANCE_M
        for ix_iy, (x, y) in enumerate(nodes):
            if not (self.walkable(x, y) if near[ix_iy] else _inside_polygon(self.walkable_area, x, y)):
                ix, iy = ix_iy % self.start_grid.count_x, ix_iy // self.start_grid.count_x
                raise invalid("start_grid", MISSING, f"node ({ix}, {iy}) at ({x:.2f}, {y:.2f}) is not walkable "
                                                     "(outside walkable_area or inside an occluder)")

    def all_signs(self) -> list[Sign]:
        return list(self._placed.values())

    def pois(self) -> list[Sign]:
        """The signs flagged `poi`, in file order."""
        return [s for s in self._placed.values() if s.is_poi]

    def sign(self, name: str) -> Sign:
        try:
            return self._placed[name]
        except KeyError:
            near = difflib.get_close_matches(name, list(self._placed), n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else f"; signs: {', '.join(self._placed)}"
            raise KeyError(f"world {self.name!r} has no sign {name!r}{hint}") from None

    def start_nodes(self) -> list[tuple[float, float]]:
        return self.start_grid.nodes()

    def start_headings_rad(self) -> list[float]:
        return self.start_grid.headings_rad()

    def walkable(self, x: float, y: float) -> bool:
        """Inside the walkable polygon and not inside an occluder standing on the ground."""
        if not _inside_polygon(self.walkable_area, x, y):
            return False
        return not any(o.stands_on_ground and o.contains(x, y) for o in self.occluders)

    def first_contact(self, path_xy: np.ndarray, radius_m: float) -> tuple[int, str] | None:
        """(index, obstacle name) of the first point of a top-view path where a disc of `radius_m` (the robot's
        footprint) touches a facade or an occluder standing on the ground; None when the path stays clear.
        Obstacles the path's first point already touches are ignored: a start node may lie close to a pole."""
        given = np.asarray(path_xy, dtype=float).reshape(-1, 2)
        if len(given) == 0:
            return None
        path, source = _densify(given, max(radius_m, 0.01) / 2.0)  # no step may jump over a thin wall
        names, clearances = [], []
        for f in self.facades:
            names.append(f.name)
            clearances.append(_segment_distances(path, np.array(f.start), np.array(f.end)))
        for o in self.occluders:
            if o.stands_on_ground:
                names.append(o.name)
                clearances.append(o.distances(path))
        touching = np.array(clearances) <= radius_m  # obstacles x points
        clear_at_start = ~touching[:, 0]
        touching, names = touching[clear_at_start], [n for n, keep in zip(names, clear_at_start) if keep]
        hits = np.flatnonzero(touching.any(axis=0))
        if len(hits) == 0:
            return None
        first = int(hits[0])
        return int(source[first]), names[int(np.argmax(touching[:, first]))]

    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) of everything in the world, top view."""
        pts = [np.array(self.walkable_area)]
        pts += [np.array([f.start, f.end]) for f in self.facades]
        for o in self.occluders:
            r = o.radius_m if o.shape == "cylinder" else math.hypot(o.length_m or 0, o.width_m or 0) / 2
            pts.append(np.array(o.center) + [[-r, -r], [r, r]])
        allp = np.concatenate(pts)
        return float(allp[:, 0].min()), float(allp[:, 1].min()), float(allp[:, 0].max()), float(allp[:, 1].max())


def optimal_distance_m(sign_height_m: float, fy_px: float, image_height_px: int, optimal_ratio: float = 0.10) -> float:
    """z-depth at which a sign of this height fills `optimal_ratio` of the image height (pinhole, facing it)."""
    if sign_height_m <= 0 or fy_px <= 0 or image_height_px <= 0 or not 0 < optimal_ratio < 1:
        raise ValueError(f"optimal distance needs positive sizes and a ratio in (0, 1): sign {sign_height_m} m, "
                         f"fy {fy_px} px, image height {image_height_px} px, ratio {optimal_ratio}")
    return fy_px * sign_height_m / (optimal_ratio * image_height_px)


def optimal_viewpoint(sign: Sign, fy_px: float, image_height_px: int,
                      optimal_ratio: float = 0.10) -> tuple[float, float, float]:
    """(x_m, y_m, yaw_rad) of the CAMERA on the sign's normal, at the optimal distance, facing the sign."""
    z = optimal_distance_m(sign.height_m, fy_px, image_height_px, optimal_ratio)
    n = sign.normal
    yaw = math.atan2(-n[1], -n[0])
    return sign.x_m + z * n[0], sign.y_m + z * n[1], yaw


def load_world(path: str | Path) -> World:
    """Load and validate a world file. Raises ConfigError naming file, key and value."""
    path = Path(path)
    return world_from_data(read_yaml(path), str(path))


def world_from_data(data: Any, source: str) -> World:
    """A world from the plain data of a world file (as `read_yaml` returns it), checked as `load_world` checks it."""
    check_kind(data, source, World, "a world file", {"a robot config": ROBOT_CONFIG_KEYS})
    return build(World, data, source)


def _unique(key: str, names: list[str]) -> None:
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise invalid(key, MISSING, f"duplicate name(s) {', '.join(shown(d) for d in dupes)}")


def _place_sign(s: SignSpec, facades: dict[str, Facade], key: str) -> Sign:
    facade = facades.get(s.facade)
    if facade is None:
        near = difflib.get_close_matches(s.facade, list(facades), n=1)
        hint = f" (did you mean {shown(near[0])}?)" if near else ""
        raise invalid(f"{key}.facade", s.facade, f"no facade of that name{hint}")
    tol = _GEOMETRY_TOLERANCE_M
    if s.along_m - s.width_m / 2 < -tol or s.along_m + s.width_m / 2 > facade.length_m + tol:
        raise invalid(key, MISSING, f"sign {shown(s.name)}: along_m {s.along_m:g} +- width_m/2 {s.width_m / 2:g} "
                                    f"leaves facade {shown(facade.name)} (0..{facade.length_m:.3f} m)")
    if s.center_height_m - s.height_m / 2 < -tol or s.center_height_m + s.height_m / 2 > facade.height_m + tol:
        raise invalid(key, MISSING, f"sign {shown(s.name)}: center_height_m {s.center_height_m:g} +- height_m/2 "
                                    f"{s.height_m / 2:g} leaves facade {shown(facade.name)} "
                                    f"(0..{facade.height_m:g} m high)")
    centre = np.array(facade.start, float) + s.along_m * facade.direction
    n = facade.normal
    return Sign(name=s.name, text=s.text, is_poi=s.poi, facade=s.facade, along_m=s.along_m, width_m=s.width_m,
                height_m=s.height_m, x_m=float(centre[0]), y_m=float(centre[1]), z_m=s.center_height_m,
                normal_yaw_rad=math.atan2(n[1], n[0]), background_bgr=s.background_bgr, text_bgr=s.text_bgr,
                font=s.font, bold=s.bold,
                font_file=None if s.font_file is None else _font_path(s.font_file, f"{key}.font_file"),
                board=s.board)


def _font_path(given: str, key: str) -> str:
    """The absolute path of a sign's font file (a path, or a file name in FONT_DIRS), checked to be a font that
    OpenCV draws."""
    import cv2  # only worlds with font files need it here

    if not hasattr(cv2, "FontFace"):
        raise invalid(key, given, f"drawing a font file needs OpenCV >= 5 (cv2.FontFace); this is {cv2.__version__}")
    path = Path(given).expanduser()
    try:
        found = path.resolve() if path.is_file() else _system_fonts().get(given)
    except (OSError, RuntimeError):  # a name too long for a path, a symlink loop
        found = None
    if found is None:
        where = "" if path.name != given else f" (looked in {', '.join(str(d) for d in FONT_DIRS if d.is_dir())})"
        raise invalid(key, given, f"no such font file{where}")
    if not cv2.FontFace(str(found)).getName():
        raise invalid(key, given, f"{found} is not a font OpenCV can read (TrueType or OpenType)")
    return str(found)


@functools.lru_cache(maxsize=1)
def _system_fonts() -> dict[str, Path]:
    """Every file in FONT_DIRS by its name (the first in sorted order where names repeat)."""
    found: dict[str, Path] = {}
    for folder in FONT_DIRS:
        if folder.is_dir():
            for file in sorted(folder.rglob("*")):
                if file.is_file():
                    found.setdefault(file.name, file.resolve())
    return found


def _check_no_overlap(signs: tuple[SignSpec, ...]) -> None:
    for i, a in enumerate(signs):
        for j, b in enumerate(signs[i + 1:], start=i + 1):
            if a.facade != b.facade:
                continue
            apart_s = abs(a.along_m - b.along_m) >= (a.width_m + b.width_m) / 2 - _GEOMETRY_TOLERANCE_M
            apart_z = abs(a.center_height_m - b.center_height_m) >= (a.height_m + b.height_m) / 2 - 1e-6
            if not (apart_s or apart_z):
                raise invalid(f"signs[{j}]", MISSING, f"signs {shown(a.name)} and {shown(b.name)} overlap on facade "
                                                      f"{shown(a.facade)}")


def _polygon_area(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _densify(path: np.ndarray, step_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The path with points added so that none is more than `step_m` from the next, and for each point the index
    of the given point it lies after."""
    steps = np.diff(path, axis=0)
    counts = np.maximum(1, np.ceil(np.linalg.norm(steps, axis=1) / step_m)).astype(int)
    segment = np.repeat(np.arange(len(steps)), counts)
    first_of_segment = np.repeat(np.cumsum(counts) - counts, counts)
    share = (np.arange(len(segment)) - first_of_segment + 1) / counts[segment]
    points = path[segment] + share[:, None] * steps[segment]
    return np.concatenate([path[:1], points]), np.concatenate([[0], segment + 1])


def _segment_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of each point (N x 2) to the segment a-b."""
    ab = b - a
    t = np.clip((points - a) @ ab / float(ab @ ab), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


def _inside_polygon(p: Sequence[Sequence[float]], x: float, y: float) -> bool:
    """Even-odd rule; points on the boundary count as inside. `p` holds Python floats: numpy scalars would make
    this loop ten times slower, and a world's start grid runs it for every node."""
    inside = False
    n = len(p)
    for i in range(n):
        (x0, y0), (x1, y1) = p[i], p[(i + 1) % n]
        if _on_segment(x0, y0, x1, y1, x, y):
            return True
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
    return inside


def _on_segment(x0: float, y0: float, x1: float, y1: float, x: float, y: float) -> bool:
    cross = (x1 - x0) * (y - y0) - (y1 - y0) * (x - x0)
    if abs(cross) > 1e-9 * max(1.0, math.hypot(x1 - x0, y1 - y0)):
        return False
    return min(x0, x1) - 1e-9 <= x <= max(x0, x1) + 1e-9 and min(y0, y1) - 1e-9 <= y <= max(y0, y1) + 1e-9


__all__ = ["World", "Facade", "SignSpec", "Sign", "Occluder", "Ground", "GroundZone", "Lighting", "Sky",
           "StartGrid", "load_world", "world_from_data", "optimal_viewpoint", "optimal_distance_m", "ConfigError"]
