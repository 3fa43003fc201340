"""Templates of a sign: the sign rendered from several viewing angles and cropped, as the paper's "template of the
POI is an object image taken from various angles". Used by template matching.

The views are rendered in a copy of the world that keeps only the sign's own facade and the signs on it, so
neighbouring buildings and trees never cut into a template (a recessed storefront seen from 40 degrees would
otherwise be half hidden). Textures are seeded per surface name, so the facade looks as it does in the street.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np

from agent.kernel.interfaces import Intrinsics
from mocks.disk_cache import cache_path, load_arrays, store_arrays
from mocks.renderer import Renderer, SignView
from mocks.world import World, optimal_distance_m

MIN_VISIBLE_FRACTION = 0.95


def sign_templates(world: World, renderer_or_intrinsics: Renderer | Intrinsics, sign_name: str,
                   angles_deg: Sequence[float] = (-40, -20, 0, 20, 40), distance_m: float | None = None, *,
                   camera_z_m: float | None = None, margin_px: int = 2) -> list[np.ndarray]:
    """One crop per viewing angle: the camera on a circle around the sign centre, `angles_deg` from its normal
    (counter-clockwise seen from above), facing the centre, without noise, with only the sign's facade.

    `distance_m` defaults to the optimal distance (the sign at 10% of the image height); the camera height to the
    sign centre's, so the sign is seen straight on vertically. Each crop is the bounding box of the sign's image
    quad plus `margin_px`, except for lettering without a board: its top and bottom are the sign's own at its
    centre's column (see `_sign_rows`). Raises ValueError if the sign is not (almost) fully in view from some angle.
    """
    k = (renderer_or_intrinsics.intrinsics if isinstance(renderer_or_intrinsics, Renderer)
         else renderer_or_intrinsics)
    sign = world.sign(sign_name)
    renderer = Renderer(_sign_on_its_facade(world, sign.facade), k, cache_scene=False)  # its templates are kept
    distance = distance_m if distance_m is not None else optimal_distance_m(sign.height_m, k.fy, k.height)
    if not distance > 0:
        raise ValueError(f"template distance must be positive, got {distance} m")
    z = sign.z_m if camera_z_m is None else camera_z_m
    crops = []
    for angle in angles_deg:
        heading = sign.normal_yaw_rad + math.radians(angle)
        x = sign.x_m + distance * math.cos(heading)
        y = sign.y_m + distance * math.sin(heading)
        render = renderer.render(x, y, z, heading + math.pi, noise=False)
        view = render.sign(sign_name)
        if view is None or view.visible_fraction < MIN_VISIBLE_FRACTION:
            seen = 0.0 if view is None else view.visible_fraction
            raise ValueError(f"sign {sign_name!r} is only {seen:.0%} visible from {angle} deg at {distance:.2f} m "
                             f"(camera at {x:.2f}, {y:.2f}); choose other angles or a shorter distance")
        x0 = max(0, int(math.floor(view.quad[:, 0].min())) - margin_px)
        x1 = min(k.width, int(math.ceil(view.quad[:, 0].max())) + 1 + margin_px)
        if sign.board:
            y0 = max(0, int(math.floor(view.quad[:, 1].min())) - margin_px)
            y1 = min(k.height, int(math.ceil(view.quad[:, 1].max())) + 1 + margin_px)
        else:
            y0, y1 = _sign_rows(view, sign.height_m, k)
        crops.append(render.color[y0:y1, x0:x1].copy())
    return crops


def _sign_rows(view: SignView, height_m: float, k: Intrinsics) -> tuple[int, int]:
    """The rows (first, end) a crop spans so that its top and bottom are the sign's at the column of its centre,
    to the nearest row. Lettering without a board shows no edge of the sign, so the agent takes a template's own
    edges for the sign's (agent.perception.measure.sign_to_text_ratio): a margin, or the taller near end of a
    sign seen at an angle, would make the sign look taller than it is (by 12 to 30 % in arcade_sim). The sign is
    vertical, so along that column it is `fy * height / z` tall, z the centre's z-depth."""
    half = k.fy * height_m / view.center_z_depth_m / 2
    top = view.center_px[1] - half  # pixel centres at integers: row r spans r - 0.5 .. r + 0.5
    y0 = int(round(top + 0.5))
    y1 = y0 + int(round(2 * half))
    if y0 < 0 or y1 > k.height:
        raise ValueError(f"sign {view.name!r}: its rows {y0}..{y1} are not all in the image")
    return y0, y1


def _sign_on_its_facade(world: World, facade: str) -> World:
    """The world reduced to one facade and its signs: no other buildings, no occluders."""
    return dataclasses.replace(world, facades=tuple(f for f in world.facades if f.name == facade),
                               signs=tuple(s for s in world.signs if s.facade == facade), occluders=())


def cached_sign_templates(world: World, renderer: Renderer, sign_name: str) -> list[np.ndarray]:
    """`sign_templates` with the default views, kept on disk: rendering them builds a one-facade world per sign
    (seconds per street), and they change only with the world, the camera or the renderer's code, all of which
    are in the key. An unreadable or unwritable cache just renders them."""
    path = cache_path("templates", (world, renderer.intrinsics, sign_name))
    stored = load_arrays(path)
    if stored is not None:
        return [stored[f"t{i}"] for i in range(len(stored))]
    crops = sign_templates(world, renderer, sign_name)
    store_arrays(path, {f"t{i}": crop for i, crop in enumerate(crops)})
    return crops
