"""`gope dry-run`: the whole agent on simulated hardware in the simulated street.

`SimSetup` holds what is built once per robot config and world (renderer, POI templates, perception sessions);
`run_episode` runs one start/POI pair on fresh hardware and scores the final camera pose against the POI's optimal
viewpoint. The benchmark calls the same two functions.

Two kinds of base. `sim`: the mock base on a simulated clock, faster than real time. `dynamixel` / `create2`
(hardware in the loop): the real driver and executor on a byte-level protocol emulator (mocks/hil.py), in real
time, so perception's real duration between motions, the servos' watchdog and the serial timing are all part of
the run; the camera renders from what the emulated wheels really did. Any robot config can be dry-run: its camera
model, mount, wheel geometry and limits are used in the simulated street.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import cv2
import numpy as np

from agent.app.episode import EpisodeResult, pose_dict
from agent.app.record_run import (RecordingBase, RecordingCamera, planned_poses, record_events, recorder_for,
                                  recording_report)
from agent.app.assembly import camera_intrinsics, make_base, make_depth_estimator, make_normal_estimator, make_perception
from agent.kernel.clock import Clock, RealClock, SimClock
from agent.kernel.config_error import ConfigError
from agent.config import RobotConfig
from agent.app.robot_config import ROBOT_CONFIG_DIR, load_robot_config
from agent.app.sim_starts import default_start_in_view, start_in_view, view_pois
from agent.app.devices import BASE_DRIVERS
from agent.executor import Executor
from agent.kernel.poses import compose, wrap_angle
from agent.kernel.wheel_base import DiffDrive
from agent.perception.pipeline import Perception, PoiSpec, annotate
from agent.kernel.run_log import RunLog
from agent.state_machine import Agent, AgentContext, AgentOptions, Snapshot
from agent.kernel.wheel_base import WheelBaseConfig
from agent.kernel.interfaces import Camera, DifferentialBase, Intrinsics
from mocks.mock_base import MockBase
from mocks.hil import FaultInjector
from mocks.mock_base_config import MockBaseConfig
from mocks.mock_camera import MockCamera, MockStereoCamera, camera_world_pose
from mocks.renderer import Renderer
from mocks.sign_templates import cached_sign_templates
from mocks.world import World, load_world, optimal_viewpoint

PRIOR_POSE_SIGMA_M = 2.0  # how wrong the lost robot's pose belief is (used only to pick the nearest POI)
OAK_COLOUR_HFOV_DEG = 69.0  # an OAK-D's colour camera, nominal: the real one reads its calibration from the device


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
    board_heights: bool = True  # the robot is told each sign board's height (a POI's `sign_height_m`)

    @staticmethod
    def build(cfg: RobotConfig, world: World, *, board_heights: bool = True) -> "SimSetup":
        """Any robot config: a real camera's model is rendered by the simulator with that camera's intrinsics.
        Without `board_heights` the POIs carry no board height, as a robot whose signs were never measured: a
        geometric depth source then has the ground line and the measuring leg for its scale."""
        if cfg.camera.driver == "oak":
            intrinsics = Intrinsics.from_fov(cfg.camera.width, cfg.camera.height, math.radians(OAK_COLOUR_HFOV_DEG))
        else:
            intrinsics = camera_intrinsics(cfg)
        renderer = Renderer(world, intrinsics, seed=0)
        pois = {s.name: PoiSpec(s.name, s.text, cached_sign_templates(world, renderer, s.name), s.height_m)
                for s in world.pois()}
        map_poses = {s.name: s.map_pose() for s in world.pois()}
        sim = SimSetup(cfg, world, intrinsics, renderer, pois, map_poses,
                       make_perception(cfg, simulated=True, known_names=[p.text for p in pois.values()]))
        return sim if board_heights else sim.without_board_heights()

    def without_board_heights(self) -> "SimSetup":
        """The same street for a robot whose signs were never measured: its POIs carry no board height."""
        return dataclasses.replace(self, pois={n: dataclasses.replace(p, sign_height_m=None)
                                               for n, p in self.pois.items()}, board_heights=False)

    def optimal_camera_pose(self, poi: str) -> tuple[float, float, float]:
        return optimal_viewpoint(self.world.sign(poi), self.intrinsics.fy, self.intrinsics.height,
                                 self.cfg.planner.optimal_ratio)


@dataclass
class SimHardware:
    """The hardware of one episode: what the agent drives, and the ground truth of where the robot is."""

    clock: Clock
    base: DifferentialBase  # the mock base, or the real driver on an emulator
    truth: Any  # true_pose() and trajectory: the mock base itself, or the emulated base (mocks/hil.py)
    cfg: RobotConfig  # the robot config as the drivers see it (an emulated base's port filled in)
    fault: FaultInjector | None = None


@contextlib.contextmanager
def simulated_hardware(cfg: RobotConfig, start: tuple[float, float, float], seed: int,
                       fault: str | None = None) -> Iterator[SimHardware]:
    """The mock base on a simulated clock, or for a real base driver its emulator in real time (where `fault`, one
    of mocks.hil.FAULTS, is injected mid-drive)."""
    driver = BASE_DRIVERS[cfg.base.driver]
    if driver.emulate is None:
        if fault is not None:
            raise ConfigError("--fault", "", fault, "faults are injected into an emulated base: add --base "
                                                    "dynamixel or --base create2")
        clock = SimClock()
        base = MockBase.from_config(cfg.base, clock, seed=seed, start_pose=start)
        yield SimHardware(clock, base, base, cfg)
        return
    clock = RealClock()
    with driver.emulate(cfg.base, clock, start) as emulated:
        hil_cfg = cfg.with_overrides(base=emulated.config)
        try:
            injector = FaultInjector(emulated, fault) if fault else None
        except ValueError as exc:
            raise ConfigError("--fault", "", fault, str(exc)) from None
        yield SimHardware(clock, make_base(hil_cfg, clock), emulated, hil_cfg, injector)


def run_episode(sim: SimSetup, *, poi: str | None, start: tuple[float, float, float], seed: int,
                options: AgentOptions = AgentOptions(), run_dir: Path | None = None,
                echo: Callable[[str], None] | None = None,
                hardware_hook: Callable[[Any, Camera], Camera] | None = None, fault: str | None = None,
                record: bool = True) -> EpisodeResult:
    """One start/POI pair: the agent on fresh hardware. Writes artefacts when `run_dir` is given.

    `hardware_hook(truth, camera)` may inject faults before the run and returns the camera to use (tests): `truth`
    is the mock base, or the emulated base whose `emulator` takes the faults. An interrupt (Ctrl-C, SIGTERM)
    still leaves the scored result and the artefacts, then propagates."""
    if not sim.world.walkable(start[0], start[1]):
        raise ConfigError("--start", "", [round(v, 3) for v in start], "outside the world's walkable area")
    with simulated_hardware(sim.cfg, start, seed, fault) as hw:
        return _run_on(sim, hw, poi=poi, start=start, seed=seed, options=options, run_dir=run_dir, echo=echo,
                       hardware_hook=hardware_hook, record=record)


def _run_on(sim: SimSetup, hw: SimHardware, *, poi, start, seed, options, run_dir, echo, hardware_hook, record):
    cfg, clock, base = hw.cfg, hw.clock, hw.base
    recorder = recorder_for(run_dir, record, cfg.camera.mount, real_time=isinstance(clock, RealClock))
    if cfg.depth.source == "stereo":
        camera = MockStereoCamera(sim.renderer, hw.truth.true_pose, cfg.camera.mount, clock,
                                  baseline_m=cfg.camera.stereo_baseline_m, seed=seed)
    else:
        camera = MockCamera(sim.renderer, hw.truth.true_pose, cfg.camera.mount, clock, seed=seed)
    if hardware_hook is not None:
        camera = hardware_hook(hw.truth, camera)
    if recorder is not None:
        camera = RecordingCamera(camera, recorder, normals=cfg.perception.normal_source == "sim")
        base = RecordingBase(base, recorder, DiffDrive.from_config(cfg.base), clock.now, hw.truth.true_pose)
    sim.perception.depth = make_depth_estimator(cfg, simulated=True, seed=seed)
    sim.perception.normals = make_normal_estimator(cfg, simulated=True, seed=seed)
    rng = np.random.default_rng(seed)
    prior = (start[0] + PRIOR_POSE_SIGMA_M * rng.standard_normal(), start[1] + PRIOR_POSE_SIGMA_M *
             rng.standard_normal(), start[2])
    snapshots: list[Snapshot] = []
    plans: list[tuple[tuple[float, float, float], Any]] = []  # true pose at planning time, command
    legs: list[tuple[float, float, float]] = []  # true pose where each measuring leg began
    wall0 = time.perf_counter()
    with RunLog(run_dir / "events.jsonl" if run_dir else None, clock.now, echo) as log, base, camera:
        log.event("start", true_pose=start, poi=poi, seed=seed, depth=cfg.depth.source, method=cfg.planner.method,
                  board_heights=sim.board_heights,
                  base=cfg.base.driver, config=cfg.source, world=sim.world.name)
        executor = Executor.from_config(base, clock, cfg)
        ctx = AgentContext(cfg=cfg, camera=camera, base=base, executor=executor, perception=sim.perception,
                           pois=sim.pois, log=log, target=poi, prior_pose=prior, map_poses=sim.map_poses,
                           options=options, on_snapshot=snapshots.append)
        log.listeners.append(lambda e: plans.append((hw.truth.true_pose(), ctx.plan)) if e["event"] == "plan"
                             else None)
        log.listeners.append(lambda e: legs.append(hw.truth.true_pose()) if e["event"] == "measuring_leg" else None)
        if recorder is not None:
            record_events(log, recorder, ctx, base)
        if hw.fault is not None:
            log.listeners.append(lambda e: hw.fault.arm() if e.get("target") == "execute" else None)
        interrupted: KeyboardInterrupt | None = None
        try:
            Agent(ctx).run()
        except KeyboardInterrupt as exc:
            interrupted = exc
        finally:
            if recorder is not None:
                recorder.close()
    result = _score(sim, ctx, hw.truth, start, seed, time.perf_counter() - wall0)
    if hw.fault is not None:
        result.fault = hw.fault.report()
    if recorder is not None:
        result.recording = recording_report(recorder)
    if run_dir is not None:
        result.run_dir = str(run_dir)
        _write_artifacts(sim, run_dir, result, snapshots, plans, legs, hw.truth, executor)
    if interrupted is not None:
        raise interrupted
    return result


def _score(sim: SimSetup, ctx: AgentContext, base, start, seed: int, wall_s: float) -> EpisodeResult:
    cfg = sim.cfg
    bx, by, byaw = base.true_pose()
    cam_x, cam_y, _, cam_yaw = camera_world_pose(bx, by, byaw, cfg.camera.mount)
    result = EpisodeResult(
        outcome=ctx.state.value, reason=ctx.reason, poi=ctx.target, seed=seed, depth=cfg.depth.source,
        method=cfg.planner.method, states=ctx.states, commands=ctx.commands, start_pose=pose_dict(start),
        final_pose=pose_dict((bx, by, byaw)), final_camera_pose=pose_dict((cam_x, cam_y, cam_yaw)),
        odometry_pose=list(ctx.executor.odometry.pose), executions=[r.as_dict() for r in ctx.executions],
        wall_time_s=round(wall_s, 3), base=cfg.base.driver, executor_loop=ctx.executor.loop_stats.as_dict(),
        perception_ms=[sum(e["timings_ms"].values()) for e in ctx.log.events
                       if e["event"] == "observation" and e.get("timings_ms")],
        collision=_collision(sim, base), measuring_legs=ctx.measuring_legs)
    if ctx.target in sim.pois:
        ox, oy, oyaw = sim.optimal_camera_pose(ctx.target)
        result.optimal_viewpoint = pose_dict((ox, oy, oyaw))
        result.position_error_m = math.hypot(cam_x - ox, cam_y - oy)
        result.heading_error_deg = abs(math.degrees(wrap_angle(cam_yaw - oyaw)))
    last = ctx.sighting
    if last is not None and last.match is not None:
        result.poi_matched = bool(last.found and last.match.score >= cfg.agent.accept_score)
        result.final_score = last.match.score
    if ctx.remaining_error is not None:
        result.estimated_error_m, result.estimated_heading_error_deg = ctx.remaining_error
    if ctx.relocalised_pose is not None:
        result.relocalised_pose = pose_dict(ctx.relocalised_pose)
        result.relocalisation_error_m = math.hypot(ctx.relocalised_pose[0] - bx, ctx.relocalised_pose[1] - by)
    return result


def _collision(sim: SimSetup, base) -> dict[str, Any] | None:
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


def _write_artifacts(sim: SimSetup, run_dir: Path, result: EpisodeResult, snapshots: list[Snapshot],
                     plans, legs, base, executor: Executor) -> None:
    from mocks.map_view import MapView

    for snap in snapshots:
        cv2.imwrite(str(run_dir / f"{snap.label}.png"), annotate(snap.frame.color, snap.sighting))
    view = MapView(sim.world)
    img = view.draw()
    cfg = sim.cfg
    if result.optimal_viewpoint:
        ov = result.optimal_viewpoint
        view.draw_pose(img, ov["x"], ov["y"], math.radians(ov["yaw_deg"]), (0, 160, 0), "optimal viewpoint")
    view.draw_path(img, [camera_world_pose(x, y, yaw, cfg.camera.mount)[:2] for _, x, y, yaw in base.trajectory],
                   (0, 0, 230))
    for pose, cmd in plans:  # planned: the camera path the command would give, from where it was planned
        points = [camera_world_pose(*p, cfg.camera.mount)[:2] for p in planned_poses(pose, cmd)]
        view.draw_path(img, points, (255, 120, 0), dashed=True)  # over the driven path, which it mostly matches
    for x, y, yaw in legs:
        view.draw_pose(img, x, y, yaw, (0, 140, 255), "measuring leg")
    if result.collision:
        hit = result.collision
        view.draw_cross(img, hit["x"], hit["y"], (0, 0, 255), f"drove into {hit['obstacle']}")
    start = result.start_pose
    view.draw_pose(img, start["x"], start["y"], math.radians(start["yaw_deg"]), (90, 90, 90), "start")
    fin = result.final_pose
    view.draw_pose(img, fin["x"], fin["y"], math.radians(fin["yaw_deg"]), (0, 0, 230), "true")
    ox, oy, oyaw = _odometry_in_world(start, executor.odometry.pose)
    view.draw_pose(img, ox, oy, oyaw, (200, 0, 200), "odometry")
    cam = result.final_camera_pose
    view.draw_fov(img, cam["x"], cam["y"], math.radians(cam["yaw_deg"]), sim.intrinsics.horizontal_fov_rad, 6.0,
                  (0, 0, 230))
    _legend(img)
    cv2.imwrite(str(run_dir / "map.png"), img)
    (run_dir / "result.json").write_text(json.dumps(result.as_dict(), indent=2))


def _odometry_in_world(start: dict[str, float], odom: tuple[float, float, float]) -> tuple[float, float, float]:
    """The odometry frame starts at the start pose: express the odometry pose in the world for the map."""
    return compose((start["x"], start["y"], math.radians(start["yaw_deg"])), odom)


def _legend(img: np.ndarray) -> None:
    entries = [((255, 120, 0), "planned path (dashed)"), ((0, 0, 230), "driven path (true)"),
               ((200, 0, 200), "odometry"), ((0, 160, 0), "optimal viewpoint")]
    for i, (colour, text) in enumerate(entries):
        y = 18 + 18 * i
        cv2.line(img, (10, y), (34, y), colour, 3, cv2.LINE_AA)
        cv2.putText(img, text, (40, y + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (20, 20, 20), 1, cv2.LINE_AA)


def on_base(cfg: RobotConfig, kind: str | None) -> RobotConfig:
    """The robot on another kind of base. `sim` keeps the geometry and limits on the mock base; a real driver takes
    the base section of the shipped robot config that has one (its port is the emulator's at run time)."""
    if kind is None or kind == cfg.base.driver:
        return cfg
    if kind == "sim":
        common = {f.name: getattr(cfg.base, f.name) for f in dataclasses.fields(WheelBaseConfig)}
        return cfg.with_overrides(base=MockBaseConfig(driver="sim", **common))
    return cfg.with_overrides(base=load_robot_config(ROBOT_CONFIG_DIR / BASE_DRIVERS[kind].example).base)


def dry_run(*, config_path: Path, world_path: Path, poi: str | None, start: tuple[float, float, float] | None,
            depth: str | None, method: str | None, seed: int, out_dir: Path,
            echo: Callable[[str], None] | None, base: str | None = None, fault: str | None = None,
            record: bool = True, board_heights: bool = True) -> EpisodeResult:
    cfg = on_base(load_robot_config(config_path), base).with_overrides(depth_source=depth, method=method)
    world = load_world(world_path)
    if poi is not None and poi not in {s.name for s in world.pois()}:
        known = ", ".join(s.name for s in world.pois())
        raise ConfigError(str(world_path), "pois", poi, f"no POI of that name in this world; known: {known}")
    start_pose = (start[0], start[1], math.radians(start[2])) if start else None
    if start_pose is not None and not world.walkable(start_pose[0], start_pose[1]):  # a typo answers at once
        raise ConfigError("--start", "", [round(v, 3) for v in start_pose], "outside the world's walkable area")
    sim = SimSetup.build(cfg, world, board_heights=board_heights)
    if start_pose is None:
        start_pose = default_start_in_view(sim, seed) if poi is None else start_in_view(sim, poi, seed)
    run_dir = out_dir / f"dry-run-{time.strftime('%Y%m%d-%H%M%S')}-seed{seed}"
    run_dir.mkdir(parents=True, exist_ok=True)
    if echo and BASE_DRIVERS[cfg.base.driver].emulate is not None:
        echo(f"base: the real {cfg.base.driver} driver on an emulated {cfg.base.driver} bus, in real time")
    result = run_episode(sim, poi=poi, start=start_pose, seed=seed, run_dir=run_dir, echo=echo, fault=fault,
                         record=record)
    if result.outcome != "done" and start is not None and poi is not None and poi not in view_pois(sim, start_pose):
        result.reason += f" ({poi} is not in view from --start: leave --start out to start where it is)"
    if echo:
        for c in result.commands:
            echo("guidance: " + c["text"])
        err = result.position_error_m
        echo(f"outcome: {result.outcome}" + (f" ({result.reason})" if result.reason else ""))
        if err is not None:
            echo(f"final camera {err:.2f} m and {result.heading_error_deg:.1f}° from the optimal viewpoint"
                 + (f" (the agent's own estimate: {result.estimated_error_m:.2f} m and "
                    f"{result.estimated_heading_error_deg:.1f}°)" if result.estimated_error_m is not None else ""))
        if result.collision:
            hit = result.collision
            echo(f"warning: the true path ran into {hit['obstacle']} at x {hit['x']:.2f} m, y {hit['y']:.2f} m "
                 f"(t = {hit['t_s']:.1f} s); the simulated base drives on through obstacles, a robot would not")
        if result.relocalised_pose:
            r = result.relocalised_pose
            echo(f"relocalised at x {r['x']:.2f} m, y {r['y']:.2f} m, yaw {r['yaw_deg']:.1f}° "
                 f"(error {result.relocalisation_error_m:.2f} m)")
        echo(f"run folder: {run_dir}")
    return result
