"""`gope sim render`: what the simulated camera sees from a base pose, written as PNGs for a person to look at."""

from __future__ import annotations

import math
from pathlib import Path
import cv2
import numpy as np

from agent.kernel.camera_config import Mount
from agent.kernel.interfaces import Intrinsics
from mocks.map_view import MapView
from mocks.mock_camera import camera_world_pose
from mocks.renderer import Render, Renderer
from mocks.world import World

DEPTH_MIN_M, DEPTH_MAX_M = 0.5, 50.0  # log-scaled colour range of the depth picture
DEPTH_TICKS_M = (0.5, 1, 2, 5, 10, 20, 50)


def write_render_outputs(world: World, base_pose_xy_yaw: tuple[float, float, float], out_dir: Path,
                         intrinsics: Intrinsics, mount: Mount, seed: int) -> list[Path]:
    """Render from the base pose and write color.png, depth.png (with a scale), normals.png, signs.png (the sign
    views outlined) and map.png (top view with the camera's field of view). Returns the paths written."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    pose = camera_world_pose(*base_pose_xy_yaw, mount)
    render = Renderer(world, intrinsics, seed=seed).render(*pose, noise=True, frame_index=0)
    images = {
        "color.png": render.color,
        "depth.png": depth_picture(render.depth_m),
        "normals.png": normals_picture(render.normals),
        "signs.png": signs_picture(render),
        "map.png": map_picture(world, base_pose_xy_yaw, pose, intrinsics, render),
    }
    paths = []
    for name, image in images.items():
        path = out_dir / name
        if not cv2.imwrite(str(path), image):
            raise OSError(f"could not write {path}")
        paths.append(path)
    return paths


def depth_picture(depth_m: np.ndarray) -> np.ndarray:
    """z-depth in a log-scaled colour map (no return in black), with a labelled colour bar on the right."""
    finite = np.isfinite(depth_m)
    span = math.log(DEPTH_MAX_M / DEPTH_MIN_M)
    scaled = np.log(np.clip(np.where(finite, depth_m, DEPTH_MAX_M), DEPTH_MIN_M, DEPTH_MAX_M) / DEPTH_MIN_M) / span
    img = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    img[~finite] = 0
    h = img.shape[0]
    bar = np.zeros((h, 90, 3), np.uint8)
    ramp = np.linspace(255, 0, h - 20).astype(np.uint8)[:, None]
    bar[10:h - 10, 8:28] = cv2.applyColorMap(np.repeat(ramp, 20, 1), cv2.COLORMAP_TURBO)
    for tick in DEPTH_TICKS_M:
        v = 10 + int(round((1 - math.log(tick / DEPTH_MIN_M) / span) * (h - 21)))
        cv2.line(bar, (28, v), (34, v), (255, 255, 255), 1)
        cv2.putText(bar, f"{tick:g} m", (37, v + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return np.hstack([img, bar])


def normals_picture(normals: np.ndarray) -> np.ndarray:
    """Optical-frame normals as colours: (x, y, z) in [-1, 1] -> (R, G, B); zero normals (sky) black."""
    rgb = ((normals + 1.0) * 127.5).clip(0, 255).astype(np.uint8)
    rgb[~normals.any(axis=2)] = 0
    return rgb[..., ::-1].copy()


def signs_picture(render: Render) -> np.ndarray:
    """The colour image with every sign in view outlined (POIs red) and labelled with its visible share."""
    img = render.color.copy()
    for s in render.signs:
        colour = (0, 0, 255) if s.is_poi else (255, 160, 0)
        cv2.polylines(img, [np.round(s.quad).astype(np.int32)], True, colour, 1, cv2.LINE_AA)
        x0, y0, x1, y1 = s.box
        cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), colour, 1)
        cv2.putText(img, f"{s.name} {s.visible_fraction:.0%}", (x0, max(10, y0 - 4)), cv2.FONT_HERSHEY_SIMPLEX,
                    0.4, colour, 1, cv2.LINE_AA)
    return img


def map_picture(world: World, base_pose_xy_yaw: tuple[float, float, float],
                camera: tuple[float, float, float, float], intrinsics: Intrinsics, render: Render) -> np.ndarray:
    """The top view with the camera's field of view, the base pose and the signs in view."""
    view = MapView(world)
    img = view.draw()
    cx, cy, _, yaw = camera
    view.draw_fov(img, cx, cy, yaw, intrinsics.horizontal_fov_rad, 12.0, (255, 120, 0))
    view.draw_pose(img, *base_pose_xy_yaw, (0, 0, 0), "robot")
    for s in render.signs:
        sign = world.sign(s.name)
        view.draw_path(img, [(cx, cy), (sign.x_m, sign.y_m)], (0, 0, 255) if s.is_poi else (255, 160, 0), 1)
    return img
