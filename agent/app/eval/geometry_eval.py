"""How well each planner reaches the true optimal viewpoint on random noise-free scenes.

Scenes: base anywhere in a 40 m square, half of them with a camera offset on the base (up to 0.4 m, any yaw for
some), horizontal FOV 60-90°, sign 2-19 m deep anywhere in the image, facade normal up to 85° from the reversed
optical axis (never within 5° of edge-on), optimal image-height share 0.05-0.3. The truth is the point on the
facade normal where the sign's image height is the optimal share, facing the sign; each command is executed as
pure SE(2) motion and the camera's final pose compared with it.

    python -m agent.app.eval.geometry_eval --scenes 20000 --seed 0 --json
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from agent.geometry import CameraMount, PoiObservation, apply_path, plan_path

IMAGE_HEIGHT_PX = 480
MIN_VIEW_ANGLE_RAD = math.radians(5.0)


def _random_scenes(rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
    """Scene parameters as arrays; rows whose facade is seen from behind or near edge-on are redrawn."""
    hfov = rng.uniform(math.radians(60), math.radians(90), n)
    tan_half = np.tan(hfov / 2)
    lateral = rng.uniform(-1, 1, n) * tan_half  # (u − cx) / fx
    tilt = rng.uniform(math.radians(-85), math.radians(85), n)
    sight = np.arctan(-lateral)  # bearing
    hidden = np.cos(tilt - sight) < math.sin(MIN_VIEW_ANGLE_RAD)  # -cos: normal vs line of sight
    while hidden.any():
        tilt[hidden] = rng.uniform(math.radians(-85), math.radians(85), int(hidden.sum()))
        hidden = np.cos(tilt - sight) < math.sin(MIN_VIEW_ANGLE_RAD)
    mounted = rng.random(n) < 0.5
    any_yaw = rng.random(n) < 0.3
    mount_yaw = np.where(any_yaw, rng.uniform(-math.pi, math.pi, n), rng.uniform(-0.2, 0.2, n))
    return dict(
        base_x=rng.uniform(-20, 20, n), base_y=rng.uniform(-20, 20, n), base_yaw=rng.uniform(-math.pi, math.pi, n),
        mount_x=np.where(mounted, rng.uniform(-0.4, 0.4, n), 0.0),
        mount_y=np.where(mounted, rng.uniform(-0.3, 0.3, n), 0.0),
        mount_yaw=np.where(mounted, mount_yaw, 0.0),
        fy=(640 / 2) / tan_half, lateral=lateral, depth=rng.uniform(2.0, 19.0, n), tilt=tilt,
        sign_height=rng.uniform(0.2, 1.2, n), optimal_ratio=rng.uniform(0.05, 0.3, n),
        normal_sign=np.where(rng.random(n) < 0.5, 1.0, -1.0))


def _rot(angle: float, x: float, y: float) -> np.ndarray:
    return np.array([math.cos(angle) * x - math.sin(angle) * y, math.sin(angle) * x + math.cos(angle) * y])


def _camera_world(base: tuple[float, float, float], mount: CameraMount) -> tuple[np.ndarray, float]:
    return np.array(base[:2]) + _rot(base[2], mount.x, mount.y), base[2] + mount.yaw


def _heading_error(a: float, b: float) -> float:
    return abs(math.remainder(a - b, math.tau))


def evaluate_methods(n_scenes: int = 20000, seed: int = 0) -> dict[str, float | int]:
    """Worst target error of `exact` and the error distribution of `paper` over `n_scenes` scenes."""
    if n_scenes < 1:
        raise ValueError(f"n_scenes must be >= 1, got {n_scenes}")
    s = _random_scenes(np.random.default_rng(seed), n_scenes)
    exact_pos, exact_head, paper_pos, paper_head, paper_centre_pos = [], [], [], [], []
    refused = 0
    for i in range(n_scenes):
        base = (float(s["base_x"][i]), float(s["base_y"][i]), float(s["base_yaw"][i]))
        mount = CameraMount(float(s["mount_x"][i]), float(s["mount_y"][i]), float(s["mount_yaw"][i]))
        cam_xy, cam_yaw = _camera_world(base, mount)
        depth, lateral, tilt = float(s["depth"][i]), float(s["lateral"][i]), float(s["tilt"][i])
        sign_cam = np.array([depth, -lateral * depth])
        normal_cam = _rot(math.pi + tilt, 1.0, 0.0)  # facing the camera
        centre_depth = float(normal_cam @ sign_cam / normal_cam[0])  # optical axis meets the facade line
        ratio = float(s["fy"][i] * s["sign_height"][i] / depth / IMAGE_HEIGHT_PX)
        optimal_ratio = float(s["optimal_ratio"][i])
        sign_world = cam_xy + _rot(cam_yaw, *sign_cam)
        normal_world = _rot(cam_yaw, *normal_cam)
        goal = sign_world + depth * ratio / optimal_ratio * normal_world
        goal_heading = math.atan2(-normal_world[1], -normal_world[0])
        obs = PoiObservation(bearing=math.atan(-lateral), z_depth=depth,
                             normal=tuple(float(s["normal_sign"][i]) * normal_cam), height_ratio=ratio,
                             center_z_depth=centre_depth if centre_depth > 0 else None)

        def land(method: str) -> tuple[float, float]:
            final_xy, final_yaw = _camera_world(apply_path(base, plan_path(obs, optimal_ratio, mount, method)),
                                                mount)
            return float(np.linalg.norm(final_xy - goal)), _heading_error(final_yaw, goal_heading)

        pos, head = land("exact")
        exact_pos.append(pos)
        exact_head.append(head)
        try:
            pos, head = land("paper")
        except ValueError:
            refused += 1
            continue
        paper_pos.append(pos)
        paper_head.append(head)
        if mount == CameraMount():
            paper_centre_pos.append(pos)
    return {
        "scenes": n_scenes, "seed": seed,
        "exact_worst_position_error_m": max(exact_pos), "exact_worst_heading_error_rad": max(exact_head),
        "paper_median_position_error_m": float(np.median(paper_pos)),
        "paper_p95_position_error_m": float(np.percentile(paper_pos, 95)),
        "paper_median_heading_error_rad": float(np.median(paper_head)),
        "paper_p95_heading_error_rad": float(np.percentile(paper_head, 95)),
        "paper_median_position_error_on_rotation_centre_m": float(np.median(paper_centre_pos)),
        "paper_refused": refused,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=20000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    result = evaluate_methods(args.scenes, args.seed)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for key, value in result.items():
            print(f"{key:52s} {value:.6g}" if isinstance(value, float) else f"{key:52s} {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
