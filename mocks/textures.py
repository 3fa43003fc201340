"""Procedural textures for the simulated street, and the mip-mapped atlas the renderer samples them from.

Every generator takes a seeded `numpy.random.Generator` and returns a uint8 BGR image whose rows run from the top
of the surface down and whose columns run left to right as seen from the front. Textures carry fine, non-repeating
detail (per-brick tones, grain) so stereo matching finds something to lock on to.
"""

from __future__ import annotations

import math
import typing
from dataclasses import dataclass
from typing import Callable, Sequence

import cv2
import numpy as np

from mocks.world import HersheyFont

FONTS: dict[str, int] = {name: getattr(cv2, name) for name in typing.get_args(HersheyFont)}


# --- noise ------------------------------------------------------------------------------------------------------

def value_noise(height: int, width: int, cell_px: float, rng: np.random.Generator,
                periodic: bool = False) -> np.ndarray:
    """Smooth noise in about [-1, 1], features `cell_px` apart; `periodic` noise tiles seamlessly."""
    cell_px = max(1.0, cell_px)
    if periodic:
        gy, gx = max(1, round(height / cell_px)), max(1, round(width / cell_px))
        grid = rng.uniform(-1, 1, (gy, gx)).astype(np.float32)
        padded = np.pad(grid, 2, mode="wrap")
        big = cv2.resize(padded, ((gx + 4) * width // gx, (gy + 4) * height // gy), interpolation=cv2.INTER_CUBIC)
        oy, ox = 2 * height // gy, 2 * width // gx
        return big[oy:oy + height, ox:ox + width]
    gy, gx = int(math.ceil(height / cell_px)) + 2, int(math.ceil(width / cell_px)) + 2
    grid = rng.uniform(-1, 1, (gy, gx)).astype(np.float32)
    big = cv2.resize(grid, (int(gx * cell_px), int(gy * cell_px)), interpolation=cv2.INTER_CUBIC)
    return big[:height, :width]


def fractal_noise(height: int, width: int, cell_px: float, rng: np.random.Generator, octaves: int = 4,
                  periodic: bool = False) -> np.ndarray:
    """Sum of value-noise octaves, each half the size and amplitude of the previous one."""
    out = np.zeros((height, width), np.float32)
    amp, total = 1.0, 0.0
    for _ in range(octaves):
        out += amp * value_noise(height, width, cell_px, rng, periodic)
        total += amp
        amp, cell_px = amp * 0.5, cell_px / 2.0
    return out / total


def grain(height: int, width: int, rng: np.random.Generator) -> np.ndarray:
    """Per-texel white noise, unit variance."""
    return rng.standard_normal((height, width), dtype=np.float32)


def texture_size(length_m: float, height_m: float, px_per_m: float, min_px: int = 4) -> tuple[int, int]:
    """(width, height) in pixels of a texture of this many metres at `px_per_m`: what the generators make."""
    return max(min_px, round(length_m * px_per_m)), max(min_px, round(height_m * px_per_m))


def _tint(base_bgr: tuple[float, float, float], shade: np.ndarray) -> np.ndarray:
    """Colour image base * shade (shade ~1), float32 H x W x 3."""
    return shade[..., None] * np.asarray(base_bgr, np.float32)[None, None, :]


def _to_u8(img: np.ndarray) -> np.ndarray:
    return np.clip(img, 0, 255).astype(np.uint8)


# --- facades ----------------------------------------------------------------------------------------------------

FLOOR_HEIGHT_M = 3.2
SHOPFRONT_TOP_M = 3.4  # ground storey with display windows and the fascia where signs hang


def facade_texture(kind: str, length_m: float, height_m: float, px_per_m: float, rng: np.random.Generator,
                   base_bgr: tuple[int, int, int] | None = None, shopfront: bool = True) -> np.ndarray:
    """A facade: brick, plaster or glass bands, windows on the upper floors, optionally a shopfront below."""
    w, h = texture_size(length_m, height_m, px_per_m)
    if kind == "brick":
        img = _brick(w, h, px_per_m, rng, base_bgr or (70, 90, 150))
    elif kind == "plaster":
        img = _plaster(w, h, px_per_m, rng, base_bgr or (170, 195, 215))
    elif kind == "glass":
        img = _glass_bands(w, h, px_per_m, rng, base_bgr or (150, 150, 150))
    else:
        raise ValueError(f"unknown facade texture {kind!r}")
    if kind != "glass":
        _upper_windows(img, px_per_m, rng, start_m=SHOPFRONT_TOP_M if shopfront else 0.8)
    if shopfront:
        _shopfront(img, px_per_m, rng)
    dirt = fractal_noise(h, w, 1.5 * px_per_m, rng, 3)
    img *= (1.0 + 0.06 * dirt)[..., None]
    # contact shadow: the bottom 30 cm are darker, as under a real facade
    rows = np.arange(h, dtype=np.float32)
    from_ground_m = (h - rows) / px_per_m
    img *= (1.0 - 0.25 * np.clip(1.0 - from_ground_m / 0.3, 0, 1))[:, None, None]
    return _to_u8(img)


def _brick(w: int, h: int, ppm: float, rng: np.random.Generator, base: tuple[int, int, int]) -> np.ndarray:
    course_m, brick_m, mortar_m = 0.075, 0.225, 0.012
    y = (np.arange(h)[::-1] / ppm)[:, None]  # metres above ground, so courses start at the ground
    x = (np.arange(w) / ppm)[None, :]
    course = np.floor(y / course_m).astype(np.int64)
    x_shift = x + (course % 2) * (brick_m / 2)
    brick = np.floor(x_shift / brick_m).astype(np.int64)
    in_mortar = ((y % course_m) < mortar_m) | ((x_shift % brick_m) < mortar_m)
    ids = (course * 7919 + brick * 104729) % 65521
    tones = rng.normal(1.0, 0.12, 65521).astype(np.float32)
    warm = rng.normal(0.0, 0.06, 65521).astype(np.float32)
    shade = tones[ids] + 0.05 * grain(h, w, rng)
    img = _tint(base, shade)
    img[..., 2] *= 1.0 + warm[ids]
    mortar = _tint((170, 175, 180), 1.0 + 0.05 * grain(h, w, rng))
    return np.where(in_mortar[..., None], mortar, img)


def _plaster(w: int, h: int, ppm: float, rng: np.random.Generator, base: tuple[int, int, int]) -> np.ndarray:
    shade = 1.0 + 0.07 * fractal_noise(h, w, 0.6 * ppm, rng, 5) + 0.05 * grain(h, w, rng)
    img = _tint(base, shade)
    # floor lines: a thin cornice at every storey
    y = np.arange(h)[::-1] / ppm
    cornice = (y % FLOOR_HEIGHT_M) < 0.12
    img[cornice] *= 0.82
    return img


def _glass_bands(w: int, h: int, ppm: float, rng: np.random.Generator, base: tuple[int, int, int]) -> np.ndarray:
    """Curtain wall: spandrel bands (base colour) and glass bands with mullions, reflecting sky and street."""
    y = (np.arange(h)[::-1] / ppm)[:, None]
    x = (np.arange(w) / ppm)[None, :]
    in_floor = y % FLOOR_HEIGHT_M
    glass = (in_floor > 0.9) & (in_floor < FLOOR_HEIGHT_M - 0.1)
    mullion = (x % 1.25) < 0.06
    spandrel = _tint(base, 1.0 + 0.04 * fractal_noise(h, w, 0.4 * ppm, rng, 3) + 0.04 * grain(h, w, rng))
    reflection = fractal_noise(h, w, 2.0 * ppm, rng, 4)
    sky = np.clip((in_floor - 0.9) / (FLOOR_HEIGHT_M - 1.0), 0, 1)  # brighter towards the top of each band
    glass_shade = 0.55 + 0.35 * sky + 0.25 * reflection + 0.03 * grain(h, w, rng)
    glass_img = _tint((120, 95, 70), glass_shade)
    frame = _tint((60, 60, 62), 1.0 + 0.05 * grain(h, w, rng))
    img = np.where(glass[..., None], glass_img, spandrel)
    return np.where((glass & mullion)[..., None], frame, img)


def _upper_windows(img: np.ndarray, ppm: float, rng: np.random.Generator, start_m: float) -> None:
    """Punched windows with frames, one row per storey above `start_m`."""
    h, w = img.shape[:2]
    height_m, length_m = h / ppm, w / ppm
    pitch_m = rng.uniform(1.6, 2.4)
    win_w, win_h = rng.uniform(0.8, 1.2), rng.uniform(1.2, 1.6)
    n = int((length_m - 0.4) // pitch_m)
    if n < 1:
        return
    margin = (length_m - n * pitch_m) / 2
    floor_base = start_m + 0.9
    while floor_base + win_h < height_m - 0.3:
        for i in range(n):
            x0 = margin + i * pitch_m + (pitch_m - win_w) / 2
            _window(img, ppm, x0, floor_base, win_w, win_h, rng)
        floor_base += FLOOR_HEIGHT_M


def _window(img: np.ndarray, ppm: float, x0_m: float, z0_m: float, w_m: float, h_m: float,
            rng: np.random.Generator) -> None:
    h = img.shape[0]
    c0, c1 = round(x0_m * ppm), round((x0_m + w_m) * ppm)
    r0, r1 = round(h - (z0_m + h_m) * ppm), round(h - z0_m * ppm)
    fr = max(1, round(0.06 * ppm))
    if r0 < 0 or c1 <= c0 or r1 <= r0:
        return
    img[r0:r1, c0:c1] = (205, 205, 200)  # frame
    inner = img[r0 + fr:r1 - fr, c0 + fr:c1 - fr]
    ih, iw = inner.shape[:2]
    if ih < 2 or iw < 2:
        return
    light = rng.uniform(0.35, 0.8)
    refl = 0.25 * value_noise(ih, iw, 0.5 * ppm, rng) + np.linspace(0.25, -0.1, ih, dtype=np.float32)[:, None]
    inner[:] = _tint((110, 90, 70), light + refl)
    inner[:, iw // 2 - fr // 2: iw // 2 + fr - fr // 2] = (200, 200, 195)  # centre mullion
    img[r1:r1 + fr, max(0, c0 - fr):c1 + fr] = (190, 190, 190)  # sill


def _shopfront(img: np.ndarray, ppm: float, rng: np.random.Generator) -> None:
    """Ground storey: dark fascia band (where signs hang) over display windows and a door."""
    h, w = img.shape[:2]
    length_m = w / ppm

    def rows(z_top: float, z_bottom: float) -> slice:
        return slice(max(0, round(h - z_top * ppm)), max(0, round(h - z_bottom * ppm)))

    fascia = np.asarray(rng.choice([(45, 45, 48), (70, 60, 50), (40, 50, 60), (200, 200, 200)]), np.float32)
    band = rows(SHOPFRONT_TOP_M, 2.05)
    bh = img[band].shape[0]
    img[band] = _tint(tuple(fascia), 1.0 + 0.03 * grain(bh, w, rng))
    glass = rows(2.0, 0.35)
    gh = img[glass].shape[0]
    if gh < 2:
        return
    interior = 0.45 + 0.25 * fractal_noise(gh, w, 0.8 * ppm, rng, 4) + np.linspace(0.3, 0.0, gh)[:, None]
    img[glass] = _tint((95, 85, 80), interior.astype(np.float32) + 0.02 * grain(gh, w, rng))
    x = np.arange(w) / ppm
    frame_cols = (x % 2.0) < 0.07
    img[glass][:, frame_cols] = (50, 50, 50)
    door_x = rng.uniform(0.2, max(0.25, length_m - 1.3))
    door = slice(round(door_x * ppm), round((door_x + 1.0) * ppm))
    img[rows(2.0, 0.0), door] = (70, 65, 60)
    inset = max(1, round(0.05 * ppm))
    img[rows(1.95, 0.05), door.start + inset:door.stop - inset] = (115, 100, 90)
    img[rows(0.35, 0.0)] = _tint((120, 125, 130), 1.0 + 0.05 * grain(img[rows(0.35, 0.0)].shape[0], w, rng))


# --- ground -----------------------------------------------------------------------------------------------------

def ground_tile(kind: str, size_px: int, tile_m: float, rng: np.random.Generator) -> np.ndarray:
    """A seamlessly tiling square of ground, `tile_m` metres a side."""
    ppm = size_px / tile_m
    if kind == "asphalt":
        shade = (1.0 + 0.10 * fractal_noise(size_px, size_px, 0.5 * ppm, rng, 4, periodic=True)
                 + 0.10 * grain(size_px, size_px, rng))
        stones = rng.random((size_px, size_px)) > 0.985
        shade = np.where(stones, shade * 1.5, shade)
        return _to_u8(_tint((88, 90, 92), shade))
    if kind == "pavers":
        paver_l, paver_w, joint = 0.20, 0.10, 0.008
        n_l, n_w = round(tile_m / paver_l), round(tile_m / paver_w)
        y = (np.arange(size_px) / ppm)[:, None]
        x = (np.arange(size_px) / ppm)[None, :]
        row = np.floor(y / paver_w).astype(np.int64) % n_w
        xs = (x + (row % 2) * paver_l / 2) % tile_m
        col = np.floor(xs / paver_l).astype(np.int64) % n_l
        tones = rng.normal(1.0, 0.08, (n_w, n_l)).astype(np.float32)
        hue = rng.random((n_w, n_l)) < 0.25
        joint_mask = ((y % paver_w) < joint) | ((xs % paver_l) < joint)
        shade = tones[row, col] + 0.06 * grain(size_px, size_px, rng)
        shade += 0.05 * fractal_noise(size_px, size_px, 0.5 * ppm, rng, 3, periodic=True)
        img = _tint((150, 155, 160), shade)
        img[hue[row, col]] *= np.array([0.9, 0.94, 1.04], np.float32)
        img[joint_mask] *= 0.6
        return _to_u8(img)
    raise ValueError(f"unknown ground texture {kind!r}")


# --- occluders --------------------------------------------------------------------------------------------------

OCCLUDER_COLOURS: dict[str, tuple[int, int, int]] = {
    "bark": (40, 60, 85), "foliage": (45, 110, 65), "metal": (120, 125, 128), "concrete": (165, 170, 172),
    "van": (225, 225, 222)}


def occluder_texture(kind: str, length_m: float, height_m: float, px_per_m: float, rng: np.random.Generator,
                     base_bgr: tuple[int, int, int] | None = None, periodic: bool = False) -> np.ndarray:
    """The skin of an occluder face (box side), or with `periodic` the unrolled mantle of a cylinder."""
    w, h = texture_size(length_m, height_m, px_per_m)
    if kind not in OCCLUDER_COLOURS:
        raise ValueError(f"unknown occluder texture {kind!r}")
    base = base_bgr or OCCLUDER_COLOURS[kind]
    if kind == "bark":
        # vertical streaks: per-column noise stretched along the trunk
        streaks = cv2.resize(rng.uniform(-1, 1, (max(1, h // 12), w)).astype(np.float32), (w, h),
                             interpolation=cv2.INTER_LINEAR)
        return _to_u8(_tint(base, 1.0 + 0.25 * streaks + 0.08 * grain(h, w, rng)))
    if kind == "foliage":
        blobs = fractal_noise(h, w, 0.35 * px_per_m, rng, 4, periodic=periodic)
        img = _tint(base, 0.8 + 0.45 * blobs + 0.12 * grain(h, w, rng))
        img[blobs < -0.35] *= 0.45  # gaps in the leaves are dark
        return _to_u8(img)
    if kind == "metal":
        shade = 1.0 + 0.05 * fractal_noise(h, w, 0.3 * px_per_m, rng, 3, periodic=periodic) + 0.04 * grain(h, w, rng)
        return _to_u8(_tint(base, shade * np.linspace(1.05, 0.9, h, dtype=np.float32)[:, None]))
    if kind == "concrete":
        shade = 1.0 + 0.08 * fractal_noise(h, w, 0.4 * px_per_m, rng, 4, periodic=periodic)
        return _to_u8(_tint(base, shade + 0.07 * grain(h, w, rng)))
    return _van(w, h, px_per_m, rng, base)


def _van(w: int, h: int, ppm: float, rng: np.random.Generator, body: tuple[int, int, int]) -> np.ndarray:
    """Painted body, a dark underbody, windows in the upper part: the cab's at one end of a long side (with
    wheels), the windscreen across a short side."""
    img = _tint(body, 1.0 + 0.03 * fractal_noise(h, w, 0.5 * ppm, rng, 3) + 0.02 * grain(h, w, rng))
    z = (np.arange(h)[::-1] / ppm)[:, None]
    x = (np.arange(w) / ppm)[None, :]
    height_m, length_m = h / ppm, w / ppm
    long_side = length_m > 2.5
    window_end_m = 1.3 if long_side else length_m - 0.15
    window = np.broadcast_to((z > height_m * 0.55) & (z < height_m * 0.9) & (x > 0.15) & (x < window_end_m), (h, w))
    glass = _tint((60, 50, 45), 1.0 + 0.2 * value_noise(h, w, ppm, rng))
    img[window] = glass[window]
    img[np.broadcast_to(z < 0.3, (h, w))] *= 0.35
    if long_side:
        for cx in (0.8, length_m - 0.8):
            centre = (round(cx * ppm), round(h - 0.33 * ppm))
            cv2.circle(img, centre, round(0.33 * ppm), (25, 25, 25), -1, cv2.LINE_AA)
            cv2.circle(img, centre, round(0.16 * ppm), (150, 150, 150), -1, cv2.LINE_AA)
    return _to_u8(img)


# --- signs and sky ----------------------------------------------------------------------------------------------

SIGN_MIN_PX = 8


def sign_texture(text: str, width_m: float, height_m: float, px_per_m: float, background_bgr: tuple[int, int, int],
                 text_bgr: tuple[int, int, int], font: str, bold: bool = False, supersample: int = 3, *,
                 font_file: str | None = None, backdrop: np.ndarray | None = None) -> np.ndarray:
    """A sign board: background, a thin border in the text colour, and the text as large as fits, anti-aliased.

    Drawn `supersample` times larger with LINE_AA, then area-reduced, so strokes are smooth at any font size.
    `font_file`: a TrueType / OpenType font drawn instead of the Hershey `font`. `backdrop`: lettering without a
    board, drawn on this image of the wall behind it (the texture's size) with no border.
    """
    w, h = texture_size(width_m, height_m, px_per_m, SIGN_MIN_PX)
    big_w, big_h = w * supersample, h * supersample
    if backdrop is None:
        img = np.empty((big_h, big_w, 3), np.uint8)
        img[:] = background_bgr
        border = max(1, round(0.04 * big_h))
        cv2.rectangle(img, (border, border), (big_w - 1 - border, big_h - 1 - border), text_bgr, border, cv2.LINE_AA)
    else:  # nearest-neighbour up, area down: the wall comes back unchanged between the letters
        img = cv2.resize(backdrop, (big_w, big_h), interpolation=cv2.INTER_NEAREST)
    if font_file is not None:
        _font_file_text(img, text, font_file, text_bgr)
        return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    face = FONTS[font]
    (tw, th), _ = cv2.getTextSize(text, face, 1.0, 1)
    scale = min(0.86 * big_w / tw, 0.58 * big_h / th)
    thickness = max(1, round(scale * (2.6 if bold else 1.6)))
    (tw, th), _ = cv2.getTextSize(text, face, scale, thickness)
    scale *= min(1.0, 0.86 * big_w / tw, 0.58 * big_h / th)
    (tw, th), _ = cv2.getTextSize(text, face, scale, thickness)
    origin = ((big_w - tw) // 2, (big_h + th) // 2)
    cv2.putText(img, text, origin, face, scale, text_bgr, thickness, cv2.LINE_AA)
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)


FONT_FILE_PROBE_PX = 100  # size the text is measured at before it is scaled to fit


def _font_file_text(img: np.ndarray, text: str, font_file: str, text_bgr: tuple[int, int, int]) -> None:
    """The text in a font file's face, as large as fits the same share of the image as Hershey text, its line box
    (ascenders to descenders) centred."""
    big_h, big_w = img.shape[:2]
    face = cv2.FontFace(font_file)
    _, _, tw, th = cv2.getTextSize((big_w, big_h), text, (0, 0), face, FONT_FILE_PROBE_PX)
    size = max(1, int(FONT_FILE_PROBE_PX * min(0.86 * big_w / tw, 0.58 * big_h / th)))  # whole pixels
    x, y, tw, th = cv2.getTextSize((big_w, big_h), text, (0, 0), face, size)
    cv2.putText(img, text, ((big_w - tw) // 2 - x, (big_h - th) // 2 - y), text_bgr, face, size)


def sky_strip(horizon_bgr: tuple[int, int, int], zenith_bgr: tuple[int, int, int], rows: int,
              max_tan_elevation: float) -> np.ndarray:
    """A rows x 4 gradient: row 0 at tan(elevation) = max_tan_elevation, the last row at the horizon."""
    t = np.linspace(1.0, 0.0, rows, dtype=np.float32)[:, None] ** 0.6
    col = (1 - t) * np.asarray(horizon_bgr, np.float32) + t * np.asarray(zenith_bgr, np.float32)
    return _to_u8(np.repeat(col[:, None, :], 4, axis=1))


# --- atlas ------------------------------------------------------------------------------------------------------

Size = tuple[int, int]  # width, height in pixels

# cv2.remap, which samples the atlas, refuses a source image with a side of SHRT_MAX (32767) pixels or more.
MAX_ATLAS_SIDE = 32766


def mip_sizes(width: int, height: int, min_size: int = 2) -> list[Size]:
    """The (width, height) of each level `mip_chain` makes of an image this large."""
    sizes = [(width, height)]
    while min(sizes[-1]) >= 2 * min_size:
        w, h = sizes[-1]
        sizes.append(((w + 1) // 2, (h + 1) // 2))
    return sizes


def mip_chain(img: np.ndarray, min_size: int = 2) -> list[np.ndarray]:
    """Level 0 is the image; each next level halves both sides by area averaging, down to `min_size`."""
    levels = [img]
    for size in mip_sizes(img.shape[1], img.shape[0], min_size)[1:]:
        levels.append(cv2.resize(levels[-1], size, interpolation=cv2.INTER_AREA))
    return levels


def fitting_scale(chains_at: Callable[[float], list[list[Size]]]) -> float:
    """The largest of 1, 1/2, 1/4, ... at which the mip chains `chains_at(scale)` fit one atlas: a world with more
    or larger surfaces than an atlas holds at full resolution gets coarser textures rather than no picture."""
    scale, chains = 1.0, chains_at(1.0)
    while not TextureAtlas.fits(chains):
        coarser = chains_at(scale / 2)
        if coarser == chains:  # every texture is at its smallest: more surfaces than an atlas has room for
            TextureAtlas.layout(chains)  # raises, saying how
        scale, chains = scale / 2, coarser
    return scale


@dataclass(frozen=True)
class AtlasItem:
    """Where each mip level of one texture sits in the atlas (top-left of the unpadded image, in atlas pixels)."""

    x: np.ndarray  # (levels,) float64
    y: np.ndarray
    width: np.ndarray
    height: np.ndarray

    @property
    def levels(self) -> int:
        return len(self.x)


class TextureAtlas:
    """Many textures with their mip chains packed into one image, so a single cv2.remap samples them all.

    Each level is padded by `PAD` pixels (repeated edge, or wrapped across for textures that tile around a
    cylinder) so bilinear lookups at an edge never bleed into a neighbour.
    """

    PAD = 2
    WIDTH = 8192

    def __init__(self) -> None:
        self._pending: list[tuple[list[np.ndarray], bool]] = []
        self.items: list[AtlasItem] = []
        self.image: np.ndarray | None = None

    def add(self, levels: list[np.ndarray], wrap_x: bool = False) -> int:
        """Queue a texture (its mip chain); returns the item id."""
        self._pending.append((levels, wrap_x))
        return len(self._pending) - 1

    @classmethod
    def _shelves(cls, chains: Sequence[Sequence[Size]]) -> tuple[dict[tuple[int, int], tuple[int, int]], float]:
        """Shelf-pack every level, tallest first: the top-left of each padded level by (item, level), and the
        height the atlas needs (more than MAX_ATLAS_SIDE, or more than WIDTH for a level too wide: does not fit)."""
        p = cls.PAD
        rects = sorted(((h + 2 * p, w + 2 * p, item, lvl) for item, sizes in enumerate(chains)
                        for lvl, (w, h) in enumerate(sizes)), key=lambda r: -r[0])
        if any(w > cls.WIDTH for _, w, _, _ in rects):
            return {}, math.inf
        places: dict[tuple[int, int], tuple[int, int]] = {}
        x = y = shelf_h = 0
        for h, w, item, lvl in rects:
            if x + w > cls.WIDTH:
                x, y, shelf_h = 0, y + shelf_h, 0
            places[(item, lvl)] = (x, y)
            x += w
            shelf_h = max(shelf_h, h)
        return places, y + shelf_h

    @classmethod
    def fits(cls, chains: Sequence[Sequence[Size]]) -> bool:
        """Whether textures with these mip level sizes fit one atlas."""
        return cls._shelves(chains)[1] <= MAX_ATLAS_SIDE

    @classmethod
    def layout(cls, chains: Sequence[Sequence[Size]]) -> tuple[dict[tuple[int, int], tuple[int, int]], int]:
        """The shelf packing of `_shelves`; raises ValueError if it does not fit."""
        places, height = cls._shelves(chains)
        if height == math.inf:
            widest = max(w for sizes in chains for w, _ in sizes)
            raise ValueError(f"a texture is {widest} px wide, more than the atlas ({cls.WIDTH - 2 * cls.PAD})")
        if height > MAX_ATLAS_SIDE:
            raise ValueError(f"the textures ({len(chains)}) need an atlas {height} px tall, more than OpenCV "
                             f"samples ({MAX_ATLAS_SIDE})")
        return places, int(height)

    def pack(self) -> None:
        """Shelf-pack all levels into one image."""
        p = self.PAD
        places, total_h = self.layout([[(im.shape[1], im.shape[0]) for im in levels] for levels, _ in self._pending])
        atlas = np.zeros((total_h, self.WIDTH, 3), np.uint8)
        for item, (levels, wrap_x) in enumerate(self._pending):
            xs, ys, ws, hs = [], [], [], []
            for lvl, im in enumerate(levels):
                px, py = places[(item, lvl)]
                padded = cv2.copyMakeBorder(im, p, p, 0, 0, cv2.BORDER_REPLICATE)
                padded = cv2.copyMakeBorder(padded, 0, 0, p, p, cv2.BORDER_WRAP if wrap_x else cv2.BORDER_REPLICATE)
                atlas[py:py + padded.shape[0], px:px + padded.shape[1]] = padded
                xs.append(px + p)
                ys.append(py + p)
                ws.append(im.shape[1])
                hs.append(im.shape[0])
            self.items.append(AtlasItem(np.array(xs, float), np.array(ys, float), np.array(ws, float),
                                        np.array(hs, float)))
        self.image = atlas
        self._pending = []
