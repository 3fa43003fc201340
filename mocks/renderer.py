"""Fast rendering of the simulated street from a level pinhole camera: colour, z-depth, normals and sign views.

Every surface except the ground is vertical and the camera is level, so one 2-D ray per image COLUMN finds all
surfaces that column can see (their distance, texture coordinate along the surface and normal). Along a column,
a vertical surface at z-depth t covers the rows whose viewing ray meets it between its bottom and top height; the
ground below the horizon and the sky above are analytic. Each pixel gets an index into small per-frame tables
(one entry per column and layer, per ground row, and the sky), from which depth, normals and atlas coordinates are
looked up; one cv2.remap then samples the colour from a mip-mapped texture atlas (mocks.textures), choosing the mip
level per column (per row on the ground) from the pixel's footprint, so distant signs blur like a real camera's.
Exposure changes and sensor noise are seeded by (seed, frame_index).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import zlib
from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np

from agent.kernel.interfaces import Intrinsics
from mocks import textures as tx
from mocks.disk_cache import cache_path, load_arrays, store_arrays
from mocks.world import Facade, Occluder, Sign, World

NEAR_M = 0.05
FACADE_PX_PER_M = 96.0
SIGN_PX_PER_M = 256.0
OCCLUDER_PX_PER_M = 64.0
GROUND_TILE_M = 4.0
GROUND_TILE_PX = 512
SKY_ROWS = 512
SKY_MAX_TAN = 4.0  # the sky strip spans elevations up to atan(4) = 76 degrees
MAX_LAYERS = 6  # surfaces kept per column, nearest first
SIGN_BIAS_M = 1e-4  # a sign wins the depth tie with the facade it hangs on
MIP_BIAS = 0.0  # added to log2(texels per pixel) before flooring: the level with 1-2 texels per pixel
EXPOSURE_SIGMA = 0.12  # log-gain spread between frames
WHITE_BALANCE_SIGMA = 0.02
NOISE_SIGMA = 2.0  # sensor noise, grey levels
NOISE_MARGIN = 256
OPTICS_BLUR_SIGMA_PX = 0.6

Pose = tuple[float, float, float, float]  # camera x_m, y_m, z_m, yaw_rad in the world


@dataclass(frozen=True)
class SignView:
    """One sign as the camera sees it. Pixel coordinates: x right, y down, pixel centres at integers."""

    name: str
    text: str
    is_poi: bool
    quad: np.ndarray  # 4 x 2 image corners: top-left, top-right, bottom-right, bottom-left of the sign's front
    box: tuple[int, int, int, int]  # x0, y0, x1, y1 (exclusive) of the visible pixels
    visible_fraction: float  # visible pixels / area of the quad (occlusion and image bounds)
    center_px: tuple[float, float]
    center_z_depth_m: float


@dataclass(frozen=True)
class Render:
    color: np.ndarray  # uint8 BGR H x W x 3
    depth_m: np.ndarray  # float32 z-depth, inf for sky
    normals: np.ndarray  # float32 H x W x 3, optical frame, facing the camera; zeros for sky
    signs: list[SignView]
    camera_pose: Pose

    def sign(self, name: str) -> SignView | None:
        return next((s for s in self.signs if s.name == name), None)


# --- scene preparation: surfaces and their textures, shared by every renderer of the same world -----------------

@dataclass(frozen=True)
class _Scene:
    """All vertical surfaces as arrays, and the atlas holding their textures."""

    atlas: np.ndarray
    # segments (facades, signs, box faces): start, unit direction, length, outward normal
    seg_p0: np.ndarray
    seg_dir: np.ndarray
    seg_len: np.ndarray
    seg_normal: np.ndarray
    seg_surface: np.ndarray  # surface id of each segment
    # cylinders: centre, radius
    cyl_c: np.ndarray
    cyl_r: np.ndarray
    cyl_surface: np.ndarray
    # per surface
    z0: np.ndarray
    z1: np.ndarray
    sign_index: np.ndarray  # index into `signs`, -1 if the surface is not a sign
    occluder_index: np.ndarray  # -1 for facades and signs
    bias_m: np.ndarray
    back_hidden_below_m: np.ndarray  # back faces are hidden from cameras at or below this height (-inf: never)
    level_x: np.ndarray  # (surfaces, levels) atlas position of each mip level, levels past the last repeat it
    level_y: np.ndarray
    level_sx: np.ndarray  # texels per metre across
    level_sy: np.ndarray  # texels per metre down
    level_count: np.ndarray
    ground_x: np.ndarray  # left edge of the ground tile at each mip level
    ground_zone_y: np.ndarray  # top edge of each ground texture's band (default first, then the zones)
    ground_tile_px: np.ndarray
    sky_x: float
    sky_y: float
    signs: tuple[Sign, ...]


def _shade(normal_xy: np.ndarray, world: World) -> np.ndarray:
    """Baked sun light on vertical surfaces with these outward normals."""
    light = world.lighting
    sun = light.sun_direction
    lambert = np.clip(normal_xy @ sun[:2], 0.0, None)
    return light.ambient + (1.0 - light.ambient) * lambert


def _lit(img: np.ndarray, shade: np.ndarray | float) -> np.ndarray:
    """Multiply by a shade: a scalar, or one value per texture column."""
    s = np.asarray(shade, np.float32)
    s = s[None, :, None] if s.ndim == 1 else s
    return np.clip(img.astype(np.float32) * s, 0, 255).astype(np.uint8)


Texture = Callable[[float], np.ndarray]  # pixels per metre -> a surface's lit texture, tx.texture_size() large


class _SceneBuilder:
    """The surfaces of a world (their geometry, atlas item and how to draw their texture), then their textures."""

    def __init__(self, world: World, signs: tuple[Sign, ...]) -> None:
        self.world = world
        self.atlas = tx.TextureAtlas()
        self.textures: list[tuple[Texture, tuple[float, float], float, int, bool]] = []  # size_m, px/m, min px, wrap
        self.surfaces: list[tuple[int, float, float, float, int, int, float]] = []  # item, z0, z1, len, sign, occ, bias
        self.segments: list[tuple[np.ndarray, np.ndarray, int]] = []  # start, end, surface
        self.cylinders: list[tuple[tuple[float, float], float, int]] = []  # centre, radius, surface
        self.facades()
        self.signs(signs)
        self.occluders()

    def surface(self, texture: Texture, size_m: tuple[float, float], px_per_m: float, z0: float, z1: float, *,
                min_px: int = 4, sign: int = -1, occluder: int = -1, bias_m: float = 0.0, wrap_x: bool = False) -> int:
        """A surface `size_m` (length along it, height) large, its texture `px_per_m` at full resolution."""
        self.textures.append((texture, size_m, px_per_m, min_px, wrap_x))
        self.surfaces.append((len(self.textures) - 1, z0, z1, size_m[0], sign, occluder, bias_m))
        return len(self.surfaces) - 1

    def texture_scale(self, then: list[tx.Size]) -> float:
        """The largest of full, half, quarter, ... resolution at which the surfaces' textures fit the atlas together
        with single-level images of sizes `then` (the ground and the sky, added after them)."""
        return tx.fitting_scale(lambda scale: [tx.mip_sizes(*tx.texture_size(*size_m, ppm * scale, min_px))
                                               for _, size_m, ppm, min_px, _ in self.textures] + [[s] for s in then])

    def draw_textures(self, scale: float) -> None:
        """Draw every surface's texture, `scale` times its full resolution, into the atlas."""
        for draw, _, ppm, _, wrap_x in self.textures:
            self.atlas.add(tx.mip_chain(draw(ppm * scale)), wrap_x)

    def facades(self) -> None:
        for f in self.world.facades:
            texture = functools.partial(_facade_texture, self.world.seed, f, float(_shade(f.normal, self.world)))
            surface = self.surface(texture, (f.length_m, f.height_m), FACADE_PX_PER_M, 0.0, f.height_m)
            self.segments.append((np.array(f.start, float), np.array(f.end, float), surface))

    def signs(self, signs: tuple[Sign, ...]) -> None:
        facades = {f.name: f for f in self.world.facades}
        for i, s in enumerate(signs):
            facade = facades[s.facade]
            shade = float(_shade(facade.normal, self.world))
            if s.board:
                texture = functools.partial(_sign_texture, s, 0.5 * (1.0 + shade))  # signs are lit boxes
            else:  # letters on the wall, lit as the wall is
                texture = functools.partial(_lettering_texture, self.world.seed, facade, s, shade)
            surface = self.surface(texture, (s.width_m, s.height_m), SIGN_PX_PER_M,
                                   s.z_m - s.height_m / 2, s.z_m + s.height_m / 2, min_px=tx.SIGN_MIN_PX, sign=i,
                                   bias_m=SIGN_BIAS_M)
            left = np.array([s.x_m, s.y_m]) - s.width_m / 2 * s.right
            self.segments.append((left, left + s.width_m * s.right, surface))

    def occluders(self) -> None:
        for i, o in enumerate(self.world.occluders):
            height = o.z_max_m - o.z_min_m
            if o.shape == "cylinder":
                assert o.radius_m is not None
                size_m = (2 * math.pi * o.radius_m, height)
                surface = self.surface(functools.partial(_cylinder_texture, self.world, o, size_m), size_m,
                                       OCCLUDER_PX_PER_M, o.z_min_m, o.z_max_m, occluder=i, wrap_x=True)
                self.cylinders.append((o.center, o.radius_m, surface))
                continue
            corners = o.box_corners()
            for k in range(4):
                p0, p1 = corners[k], corners[(k + 1) % 4]
                size_m = (float(np.hypot(*(p1 - p0))), height)
                normal = np.array([p1[1] - p0[1], p0[0] - p1[0]]) / size_m[0]
                texture = functools.partial(_box_face_texture, self.world, o, k, size_m,
                                            float(_shade(normal, self.world)))
                surface = self.surface(texture, size_m, OCCLUDER_PX_PER_M, o.z_min_m, o.z_max_m, occluder=i)
                self.segments.append((p0, p1, surface))


# The textures of `_SceneBuilder.surface`, drawn at the resolution the atlas has room for.

def _facade_texture(world_seed: int, f: Facade, shade: float, px_per_m: float) -> np.ndarray:
    return _lit(_facade_image(world_seed, f, px_per_m), shade)


def _sign_texture(s: Sign, light: float, px_per_m: float) -> np.ndarray:
    return _lit(tx.sign_texture(s.text, s.width_m, s.height_m, px_per_m, s.background_bgr, s.text_bgr, s.font,
                                s.bold, font_file=s.font_file), light)


def _lettering_texture(world_seed: int, f: Facade, s: Sign, shade: float, px_per_m: float) -> np.ndarray:
    """A sign without a board: its letters on the part of its facade's texture it covers (the facade drawn at the
    same share of its full resolution as the sign), so the wall shows between them."""
    wall = _facade_image(world_seed, f, px_per_m * FACADE_PX_PER_M / SIGN_PX_PER_M)
    w, h = tx.texture_size(s.width_m, s.height_m, px_per_m, tx.SIGN_MIN_PX)
    sx, sy = wall.shape[1] / f.length_m, wall.shape[0] / f.height_m  # wall texels per metre
    left_m, top_m = s.along_m - s.width_m / 2, f.height_m - (s.z_m + s.height_m / 2)  # from the wall's top left
    # texel centres of the sign's texture -> the wall's texture (pixel centres at integers in both)
    to_wall = np.array([[s.width_m * sx / w, 0.0, left_m * sx + 0.5 * s.width_m * sx / w - 0.5],
                        [0.0, s.height_m * sy / h, top_m * sy + 0.5 * s.height_m * sy / h - 0.5]])
    backdrop = cv2.warpAffine(wall, to_wall, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_REPLICATE)
    return _lit(tx.sign_texture(s.text, s.width_m, s.height_m, px_per_m, s.background_bgr, s.text_bgr, s.font,
                                s.bold, font_file=s.font_file, backdrop=backdrop), shade)


def _cylinder_texture(world: World, o: Occluder, size_m: tuple[float, float], px_per_m: float) -> np.ndarray:
    img = tx.occluder_texture(o.texture, *size_m, px_per_m, _texture_rng(world, "occluder", o.name), o.color_bgr,
                              periodic=True)
    angles = (np.arange(img.shape[1]) + 0.5) / img.shape[1] * 2 * math.pi
    return _lit(img, _shade(np.stack([np.cos(angles), np.sin(angles)], 1), world))


def _box_face_texture(world: World, o: Occluder, face: int, size_m: tuple[float, float], shade: float,
                      px_per_m: float) -> np.ndarray:
    return _lit(tx.occluder_texture(o.texture, *size_m, px_per_m, _texture_rng(world, "occluder", o.name, face),
                                    o.color_bgr), shade)


@functools.lru_cache(maxsize=1)  # renderers of one world share its scene; template worlds must not pile up
def _prepare(world: World, on_disk: bool) -> _Scene:
    """The world's scene: from the disk cache (mocks/disk_cache.py) when `on_disk`, else generated (and stored)."""
    if not on_disk:
        return _generate(world)
    path = cache_path("scenes", world)
    stored = load_arrays(path)
    if stored is not None and set(stored) == _SCENE_ARRAYS | {"sky_x", "sky_y"}:
        return _Scene(**{name: stored[name] for name in _SCENE_ARRAYS}, sky_x=float(stored["sky_x"]),
                      sky_y=float(stored["sky_y"]), signs=tuple(world.all_signs()))
    scene = _generate(world)
    store_arrays(path, {f.name: np.asarray(getattr(scene, f.name)) for f in dataclasses.fields(_Scene)
                        if f.name != "signs"})
    return scene


def _generate(world: World) -> _Scene:
    """Generate every texture of the world into one atlas and lay its surfaces out as arrays."""
    signs = tuple(world.all_signs())
    b = _SceneBuilder(world, signs)
    light = world.lighting
    ground_block, tile_x, zone_y, tile_px = _ground_block(
        world, light.ambient + (1 - light.ambient) * light.sun_direction[2])
    sky_strip = tx.sky_strip(world.sky.horizon_bgr, world.sky.zenith_bgr, SKY_ROWS, SKY_MAX_TAN)
    b.draw_textures(b.texture_scale([(im.shape[1], im.shape[0]) for im in (ground_block, sky_strip)]))
    ground_item = b.atlas.add([ground_block])
    sky_item = b.atlas.add([sky_strip])
    b.atlas.pack()

    items, z0, z1, length, sign_index, occluder_index, bias = (np.array(c) for c in zip(*b.surfaces))
    n_levels = max(it.levels for it in b.atlas.items)

    def per_level(values: list[np.ndarray]) -> np.ndarray:  # pad each surface's levels by repeating its last
        return np.array([np.concatenate([v, np.repeat(v[-1:], n_levels - len(v))]) for v in values])

    atlas_items = [b.atlas.items[i] for i in items]
    starts = np.array([s for s, _, _ in b.segments]).reshape(-1, 2)
    ends = np.array([e for _, e, _ in b.segments]).reshape(-1, 2)
    seg_len = np.hypot(*(ends - starts).T)
    seg_dir = (ends - starts) / np.maximum(seg_len, 1e-12)[:, None]
    ground, sky = b.atlas.items[ground_item], b.atlas.items[sky_item]
    return _Scene(
        atlas=b.atlas.image, seg_p0=starts, seg_dir=seg_dir, seg_len=seg_len,
        seg_normal=np.stack([seg_dir[:, 1], -seg_dir[:, 0]], 1),
        seg_surface=np.array([sf for _, _, sf in b.segments], int),
        cyl_c=np.array([c for c, _, _ in b.cylinders], float).reshape(-1, 2),
        cyl_r=np.array([r for _, r, _ in b.cylinders], float),
        cyl_surface=np.array([sf for _, _, sf in b.cylinders], int),
        z0=z0, z1=z1, sign_index=sign_index, occluder_index=occluder_index, bias_m=bias,
        back_hidden_below_m=np.array([_back_hidden_below_m(world, occ, sign)
                                      for occ, sign in zip(occluder_index, sign_index)]),
        level_x=per_level([it.x for it in atlas_items]), level_y=per_level([it.y for it in atlas_items]),
        level_sx=per_level([it.width / m for it, m in zip(atlas_items, length)]),
        level_sy=per_level([it.height / (hi - lo) for it, lo, hi in zip(atlas_items, z0, z1)]),
        level_count=np.array([it.levels for it in atlas_items]), ground_x=ground.x[0] + tile_x,
        ground_zone_y=ground.y[0] + zone_y, ground_tile_px=tile_px, sky_x=float(sky.x[0] + 1.5),
        sky_y=float(sky.y[0]), signs=signs)


_SCENE_ARRAYS = {f.name for f in dataclasses.fields(_Scene)} - {"signs", "sky_x", "sky_y"}  # stored as they are


@functools.lru_cache(maxsize=256)
def _facade_image(world_seed: int, facade: Facade, px_per_m: float) -> np.ndarray:
    """A facade's texture, generated once per process: the street and each sign template's one-facade copy of it
    (mocks/sign_templates.py) share it. Callers must not write to it."""
    img = tx.facade_texture(facade.texture, facade.length_m, facade.height_m, px_per_m,
                            np.random.default_rng([world_seed, zlib.crc32(b"facade"), zlib.crc32(facade.name.encode())]),
                            facade.color_bgr, facade.shopfront)
    img.flags.writeable = False
    return img


def _texture_rng(world: World, *key: str | int) -> np.random.Generator:
    """One seeded stream per surface, keyed by its name (stable when the file is reordered or filtered)."""
    words = [zlib.crc32(k.encode()) if isinstance(k, str) else k for k in key]
    return np.random.default_rng([world.seed, *words])


def _back_hidden_below_m(world: World, occluder: int, sign: int) -> float:
    """Up to which camera height a surface's back is never seen: signs are one-sided (always), a prism standing on
    the ground hides its back faces from any camera below its top, facades show both sides (never)."""
    if sign >= 0:
        return np.inf
    if occluder >= 0 and world.occluders[occluder].stands_on_ground:
        return world.occluders[occluder].z_max_m
    return -np.inf


def _ground_block(world: World, shade: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One band per ground texture (default first, then each zone), its mip levels side by side, wrap-padded.

    Returns the block, the left edge of each level, the top edge of each band and the tile size per level.
    """
    kinds = [world.ground.texture] + [z.texture for z in world.ground.zones]
    p = tx.TextureAtlas.PAD
    sizes = []
    size = GROUND_TILE_PX
    while size >= 2:
        sizes.append(size)
        size //= 2
    xs = np.cumsum([0] + [s + 2 * p for s in sizes[:-1]]) + p
    band_h = GROUND_TILE_PX + 2 * p
    block = np.zeros((band_h * len(kinds), int(xs[-1] + sizes[-1] + p), 3), np.uint8)
    cache: dict[str, list[np.ndarray]] = {}
    for band, kind in enumerate(kinds):
        if kind not in cache:
            tile = _lit(tx.ground_tile(kind, GROUND_TILE_PX, GROUND_TILE_M, _texture_rng(world, "ground", kind)), shade)
            cache[kind] = tx.mip_chain(tile, min_size=2)[:len(sizes)]
        for x0, level in zip(xs, cache[kind]):
            padded = cv2.copyMakeBorder(level, p, p, p, p, cv2.BORDER_WRAP)
            y0 = band * band_h
            block[y0:y0 + padded.shape[0], int(x0) - p:int(x0) - p + padded.shape[1]] = padded
    zone_y = np.arange(len(kinds)) * band_h + p
    return block, xs.astype(float), zone_y.astype(float), np.array(sizes, float)


# --- the renderer -----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Columns:
    """The MAX_LAYERS nearest surfaces along each column's ray, nearest first; `valid` is False for a miss."""

    t: np.ndarray  # (K, W) z-depth of the hit
    s: np.ndarray  # metres along the surface's texture
    surface: np.ndarray  # surface id
    normal: np.ndarray  # (K, W, 2) outward normal, world frame
    valid: np.ndarray
    vtop: np.ndarray  # the layer covers the rows v with vtop < v <= vbot (both -1 for a miss)
    vbot: np.ndarray


@dataclass(frozen=True)
class _Frame:
    """One traced view: every pixel's entry in the per-frame tables, and the atlas coordinates to sample."""

    columns: _Columns
    entry: np.ndarray  # H x W int32: layer * W + column, or ground row, or the sky entry
    map_x: np.ndarray
    map_y: np.ndarray


class Renderer:
    """Renders `world` through a level pinhole camera with `intrinsics`. `seed` drives exposure and noise.

    Per-frame tables have one entry per (layer, column), then one per image row (the ground at that row), then
    one for the sky.
    """

    def __init__(self, world: World, intrinsics: Intrinsics, seed: int = 0, *, cache_scene: bool = True) -> None:
        """`cache_scene`: keep the generated textures on disk (a street: ~80 MB, read back in a fraction of the
        seconds it takes to generate them); off for throw-away worlds."""
        self.world = world
        self.intrinsics = intrinsics
        self.seed = seed
        self._scene = _prepare(world, cache_scene)
        k = intrinsics
        w, h = k.width, k.height
        self._slope = -(np.arange(w, dtype=np.float64) - k.cx) / k.fx  # lateral ray slope per column, left > 0
        self._slope_min, self._slope_max = float(self._slope[-1]) - 1e-3, float(self._slope[0]) + 1e-3
        self._rows = np.arange(h, dtype=np.float32)[:, None]
        self._ground_first = max(0, int(math.floor(k.cy)) + 1)  # first row below the horizon
        self._ground_depth_per_m = np.full(h, np.inf)  # ground z-depth per row, per metre of camera height
        self._ground_depth_per_m[self._ground_first:] = k.fy / (np.arange(self._ground_first, h) - k.cy)
        self._layer_entries = MAX_LAYERS * w
        self._sky_entry = self._layer_entries + h
        self._base_entry = np.empty((h, w), np.int32)
        self._base_entry[:self._ground_first] = self._sky_entry
        self._base_entry[self._ground_first:] = (self._layer_entries + np.arange(self._ground_first, h))[:, None]
        self._noise = np.random.default_rng([seed, 0x5EED]).normal(
            0.0, NOISE_SIGMA, (h + NOISE_MARGIN, w + NOISE_MARGIN, 3)).round().astype(np.int16)

    # -- public ---------------------------------------------------------------------------------------------------

    def render(self, camera_x_m: float, camera_y_m: float, camera_z_m: float, camera_yaw_rad: float, *,
               noise: bool = True, frame_index: int = 0, with_occluders: bool = True) -> Render:
        """Colour, z-depth, normals and sign views from a level camera at this world pose.

        `with_occluders=False` leaves trees, poles and vans out (for clean sign templates).
        """
        pose = _checked_pose(camera_x_m, camera_y_m, camera_z_m, camera_yaw_rad)
        frame = self._trace(pose, with_occluders)
        color = self._expose(frame, noise, frame_index, camera=0)
        depth_tab, normal_tab, sign_tab = self._surface_tables(frame.columns, pose)
        depth = np.take(depth_tab, frame.entry)
        normals = np.take(normal_tab, frame.entry, axis=0)
        return Render(color, depth, normals, self._sign_views(frame, sign_tab, pose), pose)

    def render_stereo(self, camera_x_m: float, camera_y_m: float, camera_z_m: float, camera_yaw_rad: float, *,
                      baseline_m: float, noise: bool = True, frame_index: int = 0) -> tuple[Render, np.ndarray]:
        """A rectified horizontal pair: the left (reference) camera at the pose, the right one `baseline_m` to its
        right, same heading. Returns the left render and the right colour image."""
        if not (math.isfinite(baseline_m) and baseline_m > 0):
            raise ValueError(f"stereo baseline must be a positive number of metres, got {baseline_m}")
        left = self.render(camera_x_m, camera_y_m, camera_z_m, camera_yaw_rad, noise=noise, frame_index=frame_index)
        right_pose = _checked_pose(camera_x_m + baseline_m * math.sin(camera_yaw_rad),
                                   camera_y_m - baseline_m * math.cos(camera_yaw_rad), camera_z_m, camera_yaw_rad)
        right = self._trace(right_pose, with_occluders=True)
        return left, self._expose(right, noise, frame_index, camera=1)

    # -- tracing --------------------------------------------------------------------------------------------------

    def _trace(self, pose: Pose, with_occluders: bool) -> _Frame:
        cam_x, cam_y, cam_z, yaw = pose
        cam = np.array([cam_x, cam_y])
        fwd = np.array([math.cos(yaw), math.sin(yaw)])
        left = np.array([-fwd[1], fwd[0]])
        rays = fwd[None, :] + self._slope[:, None] * left[None, :]  # (W, 2); forward component 1, so t is z-depth
        columns = self._nearest_layers(cam, cam_z, fwd, left, rays, with_occluders)
        mx_tab, my0_tab, my1_tab = self._texture_tables(columns, cam_z, rays, left)
        entry = self._paint(columns)
        map_x = np.take(mx_tab, entry)
        map_y = np.take(my1_tab, entry)
        map_y *= self._rows
        map_y += np.take(my0_tab, entry)
        self._ground_coords(entry, map_x, map_y, cam, cam_z, rays)
        return _Frame(columns, entry, map_x, map_y)

    def _nearest_layers(self, cam: np.ndarray, cam_z: float, fwd: np.ndarray, left: np.ndarray, rays: np.ndarray,
                        with_occluders: bool) -> _Columns:
        sc, k = self._scene, self.intrinsics
        t, s, normal, surface = self._hits(cam, cam_z, fwd, left, rays, with_occluders)
        key = t - sc.bias_m[surface]
        if key.shape[0] > MAX_LAYERS:
            keep = np.argpartition(key, MAX_LAYERS - 1, axis=0)[:MAX_LAYERS]
            key = np.take_along_axis(key, keep, 0)
            keep = np.take_along_axis(keep, np.argsort(key, axis=0), 0)
        else:
            keep = np.argsort(key, axis=0)
        pick = functools.partial(_pick_rows, keep, MAX_LAYERS)
        t, s, surface = pick(t, np.inf), pick(s, 0.0), pick(surface, 0)
        normal = np.stack([pick(normal[..., 0], 0.0), pick(normal[..., 1], 0.0)], -1)
        valid = np.isfinite(t)
        t_safe = np.where(valid, t, 1.0)
        vtop = np.where(valid, k.cy + (cam_z - sc.z1[surface]) * k.fy / t_safe, -1.0)
        vbot = np.where(valid, k.cy + (cam_z - sc.z0[surface]) * k.fy / t_safe, -1.0)
        return _Columns(t_safe, s, surface, normal, valid, vtop, vbot)

    def _hits(self, cam: np.ndarray, cam_z: float, fwd: np.ndarray, left: np.ndarray, rays: np.ndarray,
              with_occluders: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every ray-surface hit per column: t (z-depth, inf for a miss), s, outward normal, surface id.

        Rows are the candidate surfaces in the field of view: segments, then cylinder entries and exits.
        """
        sc = self._scene
        w = rays.shape[0]
        dx, dy = rays[None, :, 0].astype(np.float32), rays[None, :, 1].astype(np.float32)
        inf = np.float32(np.inf)
        out_t, out_s, out_n, out_surface = [], [], [], []
        segs = self._segments_in_view(cam, fwd, left, with_occluders)
        if len(segs):
            rel = (sc.seg_p0[segs] - cam).astype(np.float32)
            ux, uy = sc.seg_dir[segs, 0:1].astype(np.float32), sc.seg_dir[segs, 1:2].astype(np.float32)
            with np.errstate(divide="ignore", invalid="ignore"):
                inv = 1.0 / (dx * uy - dy * ux)
                t = (rel[:, 0:1] * uy - rel[:, 1:2] * ux) * inv
                s = (rel[:, 0:1] * dy - rel[:, 1:2] * dx) * inv
            normal = sc.seg_normal[segs].astype(np.float32)
            ok = (t > NEAR_M) & (s >= 0) & (s <= sc.seg_len[segs, None].astype(np.float32))
            facing_away = (normal[:, 0:1] * dx + normal[:, 1:2] * dy) > 0
            ok &= ~((sc.back_hidden_below_m[sc.seg_surface[segs]] >= cam_z)[:, None] & facing_away)
            out_t.append(np.where(ok, t, inf))
            out_s.append(s)
            out_n.append(np.broadcast_to(normal[:, None, :], (len(segs), w, 2)))
            out_surface.append(np.broadcast_to(sc.seg_surface[segs, None], t.shape))
        cyls = self._cylinders_in_view(cam, fwd, left, with_occluders)
        if len(cyls):
            radius = sc.cyl_r[cyls]
            rel = (cam - sc.cyl_c[cyls]).astype(np.float32)
            a = dx * dx + dy * dy
            b = 2.0 * (rel[:, 0:1] * dx + rel[:, 1:2] * dy)
            c = ((rel * rel).sum(1) - radius ** 2).astype(np.float32)[:, None]
            disc = b * b - 4 * a * c
            root = np.sqrt(np.maximum(disc, 0.0))
            # the far side shows when the camera is inside the footprint or sees over or under the cylinder
            show_far = (sc.back_hidden_below_m[sc.cyl_surface[cyls]] < cam_z) | (c[:, 0] < 0)
            for side, allowed in ((-1.0, np.ones_like(show_far)), (1.0, show_far)):
                t = (-b + side * root) / (2 * a)
                ok = (disc > 0) & (t > NEAR_M) & allowed[:, None]
                hx, hy = rel[:, 0:1] + t * dx, rel[:, 1:2] + t * dy
                angle = np.arctan2(hy, hx)
                angle += np.float32(2 * math.pi) * (angle < 0)  # s runs counter-clockwise from +x
                out_t.append(np.where(ok, t, inf))
                out_s.append(angle * radius.astype(np.float32)[:, None])
                inv_len = 1.0 / np.maximum(np.hypot(hx, hy), np.float32(1e-9))  # exactly unit, not hit / radius
                out_n.append(np.stack([hx * inv_len, hy * inv_len], -1))
                out_surface.append(np.broadcast_to(sc.cyl_surface[cyls, None], t.shape))
        if not out_t:
            return (np.full((1, w), inf), np.zeros((1, w), np.float32), np.zeros((1, w, 2), np.float32),
                    np.zeros((1, w), int))
        return np.concatenate(out_t), np.concatenate(out_s), np.concatenate(out_n), np.concatenate(out_surface)

    def _segments_in_view(self, cam: np.ndarray, fwd: np.ndarray, left: np.ndarray,
                          with_occluders: bool) -> np.ndarray:
        """Segments that can meet some column's ray: not wholly behind the camera or beside the field of view."""
        sc = self._scene
        ends = (sc.seg_p0 - cam, sc.seg_p0 + sc.seg_len[:, None] * sc.seg_dir - cam)
        f, lat = [e @ fwd for e in ends], [e @ left for e in ends]
        behind = (f[0] < NEAR_M) & (f[1] < NEAR_M)
        beyond_left = (lat[0] - self._slope_max * f[0] > 0) & (lat[1] - self._slope_max * f[1] > 0)
        beyond_right = (lat[0] - self._slope_min * f[0] < 0) & (lat[1] - self._slope_min * f[1] < 0)
        keep = ~(behind | beyond_left | beyond_right)
        if not with_occluders:
            keep &= sc.occluder_index[sc.seg_surface] < 0
        return np.flatnonzero(keep)

    def _cylinders_in_view(self, cam: np.ndarray, fwd: np.ndarray, left: np.ndarray,
                           with_occluders: bool) -> np.ndarray:
        sc = self._scene
        if not with_occluders or not len(sc.cyl_c):
            return np.zeros(0, int)
        rel = sc.cyl_c - cam
        f, lat, r = rel @ fwd, rel @ left, sc.cyl_r
        behind = f + r < NEAR_M
        beyond_left = (lat - self._slope_max * f) / math.hypot(1.0, self._slope_max) > r
        beyond_right = (self._slope_min * f - lat) / math.hypot(1.0, self._slope_min) > r
        return np.flatnonzero(~(behind | beyond_left | beyond_right))

    def _texture_tables(self, columns: _Columns, cam_z: float, rays: np.ndarray,
                        left: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Atlas coordinates per entry: map_x, and map_y = my0 + my1 * row. The mip level follows the footprint."""
        sc, k = self._scene, self.intrinsics
        t, surface, n = columns.t, columns.surface, columns.normal
        # metres of surface per pixel: across (foreshortened by the incidence angle), and down (t / fy)
        d_du = -left / k.fx
        n_dot_d = n[..., 0] * rays[None, :, 0] + n[..., 1] * rays[None, :, 1]
        n_dot_d = np.where(np.abs(n_dot_d) < 0.02, np.copysign(0.02, n_dot_d), n_dot_d)
        ratio = (n[..., 0] * d_du[0] + n[..., 1] * d_du[1]) / n_dot_d
        across = t * np.hypot(d_du[0] - rays[None, :, 0] * ratio, d_du[1] - rays[None, :, 1] * ratio)
        texels = np.maximum(across * sc.level_sx[surface, 0], t / k.fy * sc.level_sy[surface, 0])
        level = np.floor(np.log2(np.maximum(texels, 1e-6)) + MIP_BIAS).astype(int)
        level = np.clip(level, 0, sc.level_count[surface] - 1)
        sx, sy = sc.level_sx[surface, level], sc.level_sy[surface, level]
        n_entries = self._sky_entry + 1
        mx, my0, my1 = (np.zeros(n_entries, np.float32) for _ in range(3))
        layers = slice(0, self._layer_entries)
        mx[layers] = (sc.level_x[surface, level] + columns.s * sx - 0.5).ravel()
        my0[layers] = (sc.level_y[surface, level] - 0.5 + (sc.z1[surface] - cam_z - k.cy * t / k.fy) * sy).ravel()
        my1[layers] = (t * sy / k.fy).ravel()
        # the sky strip is indexed by tan(elevation) = (cy - v) / fy, linear in the row
        last = SKY_ROWS - 1
        mx[self._sky_entry] = sc.sky_x
        my0[self._sky_entry] = sc.sky_y + last * (1.0 - k.cy / (k.fy * SKY_MAX_TAN))
        my1[self._sky_entry] = last / (k.fy * SKY_MAX_TAN)
        return mx, my0, my1

    def _paint(self, columns: _Columns) -> np.ndarray:
        """Entry per pixel: ground or sky, overpainted by the layers from far to near over the rows each covers."""
        k = self.intrinsics
        w, h = k.width, k.height
        entry = self._base_entry.copy()
        cols = np.arange(w, dtype=np.int32)
        for layer in range(MAX_LAYERS - 1, -1, -1):
            top, bot = columns.vtop[layer], columns.vbot[layer]
            ok = columns.valid[layer] & (bot >= 0) & (top < h - 1)
            if not ok.any():
                continue
            c = np.flatnonzero(ok)
            c0, c1 = int(c[0]), int(c[-1]) + 1
            r0 = max(0, int(math.floor(top[ok].min())) + 1)
            r1 = min(h, int(math.floor(bot[ok].max())) + 1)
            if r1 <= r0:
                continue
            rows = self._rows[r0:r1]
            covered = (rows > top[c0:c1].astype(np.float32)) & (rows <= bot[c0:c1].astype(np.float32))
            np.copyto(entry[r0:r1, c0:c1], layer * w + cols[c0:c1], where=covered)
        return entry

    def _ground_coords(self, entry: np.ndarray, map_x: np.ndarray, map_y: np.ndarray, cam: np.ndarray,
                       cam_z: float, rays: np.ndarray) -> None:
        """Atlas coordinates of the ground pixels, from the tiled texture of the zone each point lies in."""
        sc, k = self._scene, self.intrinsics
        g0 = self._ground_first
        if g0 >= k.height:
            return
        ground = entry[g0:] >= self._layer_entries
        if not ground.any():
            return
        depth = self._ground_depth_per_m[g0:] * cam_z
        depth32 = depth.astype(np.float32)[:, None]
        wx = depth32 * rays[None, :, 0].astype(np.float32) + np.float32(cam[0])
        wy = depth32 * rays[None, :, 1].astype(np.float32) + np.float32(cam[1])
        # mip level per row: geometric mean of the footprint along the view (stretched) and across it
        along, across = depth ** 2 / (k.fy * cam_z), depth / k.fx
        texels = np.sqrt(along * across) * (GROUND_TILE_PX / GROUND_TILE_M)
        level = np.clip(np.floor(np.log2(np.maximum(texels, 1e-6)) + MIP_BIAS).astype(int), 0,
                        len(sc.ground_tile_px) - 1)
        size = sc.ground_tile_px[level].astype(np.float32)[:, None]
        gx = _wrap(wx * (size / GROUND_TILE_M), size)
        gx += (sc.ground_x[level] - 0.5).astype(np.float32)[:, None]
        gy = _wrap(wy * (size / GROUND_TILE_M), size)
        band = np.full(wy.shape, np.float32(sc.ground_zone_y[0] - 0.5))
        for i, z in enumerate(self.world.ground.zones, start=1):
            inside = (wx >= z.x_min_m) & (wx < z.x_max_m) & (wy >= z.y_min_m) & (wy < z.y_max_m)
            band = np.where(inside, np.float32(sc.ground_zone_y[i] - 0.5), band)
        gy += band
        map_x[g0:] = np.where(ground, gx, map_x[g0:])
        map_y[g0:] = np.where(ground, gy, map_y[g0:])

    # -- colour ---------------------------------------------------------------------------------------------------

    def _expose(self, frame: _Frame, noise: bool, frame_index: int, camera: int) -> np.ndarray:
        """Sample the atlas, blur like a lens, then the seeded exposure, white balance and sensor noise."""
        map_xy, map_frac = cv2.convertMaps(frame.map_x, frame.map_y, cv2.CV_16SC2)  # fixed point: faster lookups
        color = cv2.remap(self._scene.atlas, map_xy, map_frac, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        color = cv2.GaussianBlur(color, (3, 3), OPTICS_BLUR_SIGMA_PX)
        if not noise:
            return color
        rng = np.random.default_rng([self.seed, frame_index])
        gain = math.exp(rng.normal(0.0, EXPOSURE_SIGMA)) * (1.0 + rng.normal(0.0, WHITE_BALANCE_SIGMA, 3))
        lut = np.clip(np.arange(256, dtype=np.float32)[:, None] * gain[None, :], 0, 255).astype(np.uint8)
        color = cv2.LUT(color, lut.reshape(256, 1, 3))
        # both cameras of a pair share the exposure but not the noise
        oy, ox = rng.integers(0, NOISE_MARGIN + 1, (2, 2))[camera]
        h, w = color.shape[:2]
        return cv2.add(color, self._noise[oy:oy + h, ox:ox + w], dtype=cv2.CV_8U)

    # -- depth, normals, signs ------------------------------------------------------------------------------------

    def _surface_tables(self, columns: _Columns, pose: Pose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per entry: z-depth, the normal facing the camera in the optical frame, and the sign index (-1: none)."""
        sc = self._scene
        _, _, cam_z, yaw = pose
        fwd = np.array([math.cos(yaw), math.sin(yaw)])
        left = np.array([-fwd[1], fwd[0]])
        layers, valid = slice(0, self._layer_entries), columns.valid
        n_entries = self._sky_entry + 1
        depth = np.empty(n_entries, np.float32)
        depth[layers] = np.where(valid, columns.t, np.inf).ravel()
        depth[self._layer_entries:self._sky_entry] = self._ground_depth_per_m * cam_z
        depth[self._sky_entry] = np.inf
        n = columns.normal
        n_fwd = n[..., 0] * fwd[0] + n[..., 1] * fwd[1]
        n_left = n[..., 0] * left[0] + n[..., 1] * left[1]
        facing = np.where(valid, np.where(n_fwd > 0, -1.0, 1.0), 0.0)  # flip normals of far sides to the camera
        normal = np.zeros((n_entries, 3), np.float32)
        normal[layers, 0] = (-n_left * facing).ravel()  # optical x points right, i.e. -left
        normal[layers, 2] = (n_fwd * facing).ravel()
        normal[self._layer_entries + self._ground_first:self._sky_entry, 1] = -1.0  # ground: up is -y optical
        sign = np.full(n_entries, -1, np.int32)
        sign[layers] = np.where(valid, sc.sign_index[columns.surface], -1).ravel()
        return depth, normal, sign

    def _sign_views(self, frame: _Frame, sign_tab: np.ndarray, pose: Pose) -> list[SignView]:
        """Each sign with at least one visible pixel: its quad, visible box and visible share."""
        sc, k = self._scene, self.intrinsics
        w, h = k.width, k.height
        cols = frame.columns
        layer_sign = sign_tab[:self._layer_entries].reshape(MAX_LAYERS, w)
        in_rows = (cols.vbot >= 0) & (cols.vtop < h - 1)
        views = []
        for sign_i in np.unique(layer_sign[(layer_sign >= 0) & in_rows]):
            lay, col = np.nonzero((layer_sign == sign_i) & in_rows)
            r0 = max(0, int(math.floor(cols.vtop[lay, col].min())) + 1)
            r1 = min(h, int(math.floor(cols.vbot[lay, col].max())) + 1)
            c0, c1 = int(col.min()), int(col.max()) + 1
            mine = np.take(sign_tab, frame.entry[r0:r1, c0:c1]) == sign_i
            count = int(np.count_nonzero(mine))
            sign = sc.signs[sign_i]
            quad, area = self._project_sign(sign, pose)
            if count == 0 or quad is None:
                continue
            rows_seen, cols_seen = np.flatnonzero(mine.any(1)), np.flatnonzero(mine.any(0))
            box = (c0 + int(cols_seen[0]), r0 + int(rows_seen[0]), c0 + int(cols_seen[-1]) + 1,
                   r0 + int(rows_seen[-1]) + 1)
            center, z_depth = self._project(np.array([sign.x_m, sign.y_m, sign.z_m]), pose)
            views.append(SignView(sign.name, sign.text, sign.is_poi, quad, box, count / max(area, count),
                                  (float(center[0]), float(center[1])), float(z_depth)))
        return views

    def _project(self, points: np.ndarray, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """World points (..., 3) -> pixel coordinates (..., 2) and z-depth (...)."""
        k = self.intrinsics
        x, y, z, yaw = pose
        rel = points[..., :2] - np.array([x, y])
        fwd = rel[..., 0] * math.cos(yaw) + rel[..., 1] * math.sin(yaw)
        lat = -rel[..., 0] * math.sin(yaw) + rel[..., 1] * math.cos(yaw)
        return np.stack([k.cx - k.fx * lat / fwd, k.cy - k.fy * (points[..., 2] - z) / fwd], -1), fwd

    def _project_sign(self, sign: Sign, pose: Pose) -> tuple[np.ndarray | None, float]:
        """Image quad of the sign's front (the part at least NEAR_M ahead of the camera) and its area in px."""
        corners = sign.corners_world()  # TL, TR, BR, BL
        _, depth = self._project(corners, pose)
        dl, dr = depth[0], depth[1]
        if dl < NEAR_M and dr < NEAR_M:
            return None, 0.0
        a0 = 0.0 if dl >= NEAR_M else (NEAR_M - dl) / (dr - dl)
        a1 = 1.0 if dr >= NEAR_M else (NEAR_M - dl) / (dr - dl)
        lefts, rights = corners[[0, 3]], corners[[1, 2]]
        near_left, near_right = lefts + a0 * (rights - lefts), lefts + a1 * (rights - lefts)
        quad, _ = self._project(np.array([near_left[0], near_right[0], near_right[1], near_left[1]]), pose)
        x, y = quad[:, 0], quad[:, 1]
        return quad, 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _checked_pose(x: float, y: float, z: float, yaw: float) -> Pose:
    pose = (float(x), float(y), float(z), float(yaw))
    if not all(math.isfinite(v) for v in pose):
        raise ValueError(f"camera pose must be finite, got x={x}, y={y}, z={z}, yaw={yaw}")
    if pose[2] <= 0:
        raise ValueError(f"camera height must be above the ground, got z={z} m")
    return pose


def _pick_rows(keep: np.ndarray, n: int, a: np.ndarray, fill: float) -> np.ndarray:
    """Rows `keep` (K' x W indices) of `a`, padded with `fill` to n rows."""
    out = np.take_along_axis(a, keep, 0)
    if out.shape[0] < n:
        pad = np.full((n - out.shape[0], *out.shape[1:]), fill, dtype=out.dtype)
        out = np.concatenate([out, pad])
    return out


def _wrap(x: np.ndarray, size: np.ndarray) -> np.ndarray:
    """x modulo size for positive sizes (np.mod is ten times slower)."""
    q = x / size
    np.floor(q, out=q)
    q *= size
    return x - q
