"""`gope dry-run`: the whole agent on mock hardware in the simulated street, faster than real time.

`SimSetup` holds what is built once per robot config and world (renderer, POI templates, perception sessions);
`run_episode` runs one start/POI pair on a fresh simulated clock, base and camera, and scores the final camera pose
against the POI's optimal viewpoint. The benchmark calls the same two functions.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np

from agent.assembly import camera_intrinsics, make_depth_estimator, make_normal_estimator, make_perception
from agent.clock import SimClock
from agent.config import ConfigError, RobotConfig, load_robot_config
from agent.executor import Executor
from agent.geometry import apply_path, compose, wrap_angle
from agent.perception.pipeline import Perception, PoiSpec, annotate
from agent.run_log import RunLog
from agent.state_machine import Agent, AgentContext, AgentOptions, Snapshot
from drivers.interfaces import Camera, Intrinsics
from mocks.mock_base import MockBase
from mocks.mock_camera import MockCamera, MockStereoCamera, camera_world_pose
from mocks.renderer import Renderer
from mocks.sign_templates import sign_templates
from mocks.world import World, load_world, optimal_viewpoint

PRIOR_POSE_SIGMA_M = 2.0  # how wrong the lost robot's pose belief is (used only to pick the nearest POI)


@dataclass
class SimSetup:
    """Built once per robot config and world, shared by every episode."""

    cfg: RobotConfig
    world: World
    intrinsics: Intrinsics
    renderer: Renderer
    pois: dict[str, PoiSpec]
    map_poses: dict[str, tuple[float, float, float]]
    perception: Perception

    @staticmethod
    def build(cfg: RobotConfig, world: World) -> "SimSetup":
        if cfg.camera.driver != "sim" or cfg.base.driver != "sim":
            raise ConfigError(cfg.source, "camera.driver / base.driver",
                              f"{cfg.camera.driver} / {cfg.base.driver}",
                              "dry-run needs a simulated robot config (both 'sim'), e.g. configs/robots/sim.yaml")
        intrinsics = camera_intrinsics(cfg)
        renderer = Renderer(world, intrinsics, seed=0)
        pois = {s.name: PoiSpec(s.name, s.text, sign_templates(world, renderer, s.name), s.height_m)
                for s in world.pois()}
        map_poses = {s.name: s.map_pose() for s in world.pois()}
        return SimSetup(cfg, world, intrinsics, renderer, pois, map_poses, make_perception(cfg, simulated=True))

    def optimal_camera_pose(self, poi: str) -> tuple[float, float, float]:
        return optimal_viewpoint(self.world.sign(poi), self.intrinsics.fy, self.intrinsics.height,
                                 self.cfg.planner.optimal_ratio)


def default_start(world: World, seed: int) -> tuple[float, float, float]:
    """A seeded grid node and heading of the world's start grid."""
    rng = np.random.default_rng(seed)
    nodes, headings = world.start_nodes(), world.start_headings_rad()
    x, y = nodes[int(rng.integers(len(nodes)))]
    return x, y, headings[int(rng.integers(len(headings)))]


def run_episode(sim: SimSetup, *, poi: str | None, start: tuple[float, float, float], seed: int,
                options: AgentOptions = AgentOptions(), run_dir: Path | None = None,
                echo: Callable[[str], None] | None = None,
                hardware_hook: Callable[[MockBase, Camera], Camera] | None = None) -> dict[str, Any]:
    """One start/POI pair: the agent on a fresh mock base and camera. Writes artefacts when `run_dir` is given.

    `hardware_hook(base, camera)` may inject faults before the run and returns the camera to use (tests)."""
    cfg, clock = sim.cfg, SimClock()
    if not sim.world.walkable(start[0], start[1]):
        raise ConfigError("--start", "", [round(v, 3) for v in start], "outside the world's walkable area")
    base = MockBase.from_config(cfg.base, clock, seed=seed, start_pose=start)
    if cfg.depth.source == "stereo":
        camera = MockStereoCamera(sim.renderer, base.true_pose, cfg.camera.mount, clock,
                                  baseline_m=cfg.camera.stereo_baseline_m, seed=seed)
    else:
        camera = MockCamera(sim.renderer, base.true_pose, cfg.camera.mount, clock, seed=seed)
    if hardware_hook is not None:
        camera = hardware_hook(base, camera)
    sim.perception.depth = make_depth_estimator(cfg, simulated=True, seed=seed)
    sim.perception.normals = make_normal_estimator(cfg, simulated=True, seed=seed)
    rng = np.random.default_rng(seed)
    prior = (start[0] + PRIOR_POSE_SIGMA_M * rng.standard_normal(), start[1] + PRIOR_POSE_SIGMA_M *
             rng.standard_normal(), start[2])
    snapshots: list[Snapshot] = []
    plans: list[tuple[tuple[float, float, float], Any]] = []  # true pose at planning time, command
    wall0 = time.perf_counter()
    with RunLog(run_dir / "events.jsonl" if run_dir else None, clock.now, echo) as log, base, camera:
        log.event("start", true_pose=start, poi=poi, seed=seed, depth=cfg.depth.source, method=cfg.planner.method)
        executor = Executor.from_config(base, clock, cfg)
        ctx = AgentContext(cfg=cfg, camera=camera, base=base, executor=executor, perception=sim.perception,
                           pois=sim.pois, log=log, target=poi, prior_pose=prior, map_poses=sim.map_poses,
                           options=options, on_snapshot=snapshots.append)
        log.listeners.append(lambda e: plans.append((base.true_pose(), ctx.plan)) if e["event"] == "plan" else None)
        Agent(ctx).run()
        log.event("end", outcome=ctx.state.value, reason=ctx.reason)
    result = _score(sim, ctx, base, start, seed, time.perf_counter() - wall0)
    if run_dir is not None:
        result["run_dir"] = str(run_dir)
        _write_artifacts(sim, run_dir, result, snapshots, plans, base, executor)
    return result


def _score(sim: SimSetup, ctx: AgentContext, base: MockBase, start, seed: int, wall_s: float) -> dict[str, Any]:
    cfg = sim.cfg
    bx, by, byaw = base.true_pose()
    cam_x, cam_y, _, cam_yaw = camera_world_pose(bx, by, byaw, cfg.camera.mount)
    result: dict[str, Any] = {
        "outcome": ctx.state.value, "reason": ctx.reason, "poi": ctx.target, "seed": seed,
        "depth": cfg.depth.source, "method": cfg.planner.method, "states": ctx.states, "commands": ctx.commands,
        "start_pose": _pose_dict(start), "final_pose": _pose_dict((bx, by, byaw)),
        "final_camera_pose": _pose_dict((cam_x, cam_y, cam_yaw)),
        "odometry_pose": list(ctx.executor.odometry.pose),
        "optimal_viewpoint": None, "position_error_m": None, "heading_error_deg": None,
        "poi_matched": False, "final_score": None, "relocalised_pose": None, "relocalisation_error_m": None,
        "executions": [r.as_dict() for r in ctx.executions], "wall_time_s": round(wall_s, 3),
        "perception_ms": [sum(e["timings_ms"].values()) for e in ctx.log.events
                          if e["event"] == "observation" and e.get("timings_ms")],
        "collision": _collision(sim, base),
    }
    if ctx.target in sim.pois:
        ox, oy, oyaw = sim.optimal_camera_pose(ctx.target)
        result["optimal_viewpoint"] = _pose_dict((ox, oy, oyaw))
        result["position_error_m"] = math.hypot(cam_x - ox, cam_y - oy)
        result["heading_error_deg"] = abs(math.degrees(wrap_angle(cam_yaw - oyaw)))
    last = ctx.sighting
    if last is not None and last.match is not None:
        result["poi_matched"] = bool(last.found and last.match.score >= cfg.agent.accept_score)
        result["final_score"] = last.match.score
    if ctx.relocalised_pose is not None:
        result["relocalised_pose"] = _pose_dict(ctx.relocalised_pose)
        result["relocalisation_error_m"] = math.hypot(ctx.relocalised_pose[0] - bx, ctx.relocalised_pose[1] - by)
    return result


def _collision(sim: SimSetup, base: MockBase) -> dict[str, Any] | None:
    """Where the true path first ran into a facade or an occluder, or None. The mock base has no collisions, so
    this only reports: an episode that drove through a wall still ends where odometry took it. The footprint
    (`BaseConfig.footprint_radius_m`, the wheel axle) is a lower bound on the robot's size."""
    path = np.array([(x, y) for _, x, y, _ in base.trajectory])
    contact = sim.world.first_contact(path, sim.cfg.base.footprint_radius_m)
    if contact is None:
        return None
    index, obstacle = contact
    t, x, y, _ = base.trajectory[index]
    return {"obstacle": obstacle, "t_s": round(t, 3), "x": float(x), "y": float(y)}


def _pose_dict(pose) -> dict[str, float]:
    return {"x": float(pose[0]), "y": float(pose[1]), "yaw_deg": math.degrees(float(pose[2]))}


def _write_artifacts(sim: SimSetup, run_dir: Path, result: dict[str, Any], snapshots: list[Snapshot],
                     plans, base: MockBase, executor: Executor) -> None:
    from mocks.map_view import MapView

    for snap in snapshots:
        cv2.imwrite(str(run_dir / f"{snap.label}.png"), annotate(snap.frame.color, snap.sighting))
    view = MapView(sim.world)
    img = view.draw()
    cfg = sim.cfg
    if result["optimal_viewpoint"]:
        ov = result["optimal_viewpoint"]
        view.draw_pose(img, ov["x"], ov["y"], math.radians(ov["yaw_deg"]), (0, 160, 0), "optimal viewpoint")
    for pose, cmd in plans:  # planned: the camera path the command would give, from where it was planned
        points = [camera_world_pose(*p, cfg.camera.mount)[:2] for p in _path_waypoints(pose, cmd)]
        view.draw_path(img, points, (255, 120, 0))
    view.draw_path(img, [camera_world_pose(x, y, yaw, cfg.camera.mount)[:2] for _, x, y, yaw in base.trajectory],
                   (0, 0, 230))
    if result["collision"]:
        hit = result["collision"]
        view.draw_cross(img, hit["x"], hit["y"], (0, 0, 255), f"drove into {hit['obstacle']}")
    start = result["start_pose"]
    view.draw_pose(img, start["x"], start["y"], math.radians(start["yaw_deg"]), (90, 90, 90), "start")
    fin = result["final_pose"]
    view.draw_pose(img, fin["x"], fin["y"], math.radians(fin["yaw_deg"]), (0, 0, 230), "true")
    ox, oy, oyaw = _odometry_in_world(start, executor.odometry.pose)
    view.draw_pose(img, ox, oy, oyaw, (200, 0, 200), "odometry")
    cam = result["final_camera_pose"]
    view.draw_fov(img, cam["x"], cam["y"], math.radians(cam["yaw_deg"]), sim.intrinsics.horizontal_fov_rad, 6.0,
                  (0, 0, 230))
    _legend(img)
    cv2.imwrite(str(run_dir / "map.png"), img)
    (run_dir / "result.json").write_text(json.dumps(result, indent=2))


def _path_waypoints(pose, cmd) -> list[tuple[float, float, float]]:
    """Base poses along turn1 / drive / turn2 (the centring turn was already done when the path was planned)."""
    from dataclasses import replace

    x, y, yaw = pose
    after_turn = (x, y, yaw + cmd.turn1)
    end = apply_path(pose, replace(cmd, center_turn=0.0, turn2=0.0))
    return [pose, after_turn, end]


def _odometry_in_world(start: dict[str, float], odom: tuple[float, float, float]) -> tuple[float, float, float]:
    """The odometry frame starts at the start pose: express the odometry pose in the world for the map."""
    return compose((start["x"], start["y"], math.radians(start["yaw_deg"])), odom)


def _legend(img: np.ndarray) -> None:
    entries = [((255, 120, 0), "planned path"), ((0, 0, 230), "driven path (true)"), ((200, 0, 200), "odometry"),
               ((0, 160, 0), "optimal viewpoint")]
    for i, (colour, text) in enumerate(entries):
        y = 18 + 18 * i
        cv2.line(img, (10, y), (34, y), colour, 3, cv2.LINE_AA)
        cv2.putText(img, text, (40, y + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (20, 20, 20), 1, cv2.LINE_AA)


def dry_run(*, config_path: Path, world_path: Path, poi: str | None, start: tuple[float, float, float] | None,
            depth: str | None, method: str | None, seed: int, out_dir: Path,
            echo: Callable[[str], None] | None) -> dict[str, Any]:
    cfg = load_robot_config(config_path).with_overrides(depth_source=depth, method=method)
    world = load_world(world_path)
    if poi is not None and poi not in {s.name for s in world.pois()}:
        known = ", ".join(s.name for s in world.pois())
        raise ConfigError(str(world_path), "pois", poi, f"no POI of that name in this world; known: {known}")
    start_pose = (start[0], start[1], math.radians(start[2])) if start else default_start(world, seed)
    sim = SimSetup.build(cfg, world)
    run_dir = out_dir / f"dry-run-{time.strftime('%Y%m%d-%H%M%S')}-seed{seed}"
    run_dir.mkdir(parents=True, exist_ok=True)
    result = run_episode(sim, poi=poi, start=start_pose, seed=seed, run_dir=run_dir, echo=echo)
    if echo:
        for c in result["commands"]:
            echo("guidance: " + c["text"])
        err = result["position_error_m"]
        echo(f"outcome: {result['outcome']}" + (f" ({result['reason']})" if result["reason"] else ""))
        if err is not None:
            echo(f"final camera {err:.2f} m and {result['heading_error_deg']:.1f}° from the optimal viewpoint")
        if result["collision"]:
            hit = result["collision"]
            echo(f"warning: the true path ran into {hit['obstacle']} at x {hit['x']:.2f} m, y {hit['y']:.2f} m "
                 f"(t = {hit['t_s']:.1f} s); the simulated base drives on through obstacles, a robot would not")
        if result["relocalised_pose"]:
            r = result["relocalised_pose"]
            echo(f"relocalised at x {r['x']:.2f} m, y {r['y']:.2f} m, yaw {r['yaw_deg']:.1f}° "
                 f"(error {result['relocalisation_error_m']:.2f} m)")
        echo(f"run folder: {run_dir}")
    return result
