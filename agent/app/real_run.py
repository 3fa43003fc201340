"""`gope run`: the agent on the real drivers. The robot moves only after the user says so."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any, Callable

import cv2

from agent.app.record_run import (RecordingBase, RecordingCamera, record_events, recorder_for,
                                  recording_report)
from agent.app.assembly import make_base, make_camera, make_perception
from agent.kernel.clock import RealClock
from agent.kernel.wheel_base import DiffDrive
from agent.kernel.config_error import ConfigError
from agent.config import RobotConfig
from agent.app.robot_config import load_robot_config
from agent.app.consent import user_says_yes
from agent.executor import Executor
from agent.geometry import CameraMount, plan_path
from agent.perception.pipeline import PoiSpec, annotate
from agent.kernel.run_log import RunLog
from agent.state_machine import Agent, AgentContext, Snapshot


def poi_specs_from_config(cfg: RobotConfig) -> tuple[dict[str, PoiSpec], dict[str, tuple[float, float, float]]]:
    """POIs of a robot config: template images read from disk, and map poses where the config has them."""
    specs, poses = {}, {}
    for i, poi in enumerate(cfg.pois):
        templates = []
        for j, t in enumerate(poi.templates):
            image = cv2.imread(str(cfg.resolve(t)), cv2.IMREAD_COLOR)
            if image is None:
                raise ConfigError(cfg.source, f"pois[{i}].templates[{j}]", t, "not a readable image")
            templates.append(image)
        specs[poi.name] = PoiSpec(poi.name, poi.text, templates, poi.sign_height_m)
        if poi.map_pose is not None:
            poses[poi.name] = (poi.map_pose.x_m, poi.map_pose.y_m, math.radians(poi.map_pose.yaw_deg))
    return specs, poses


def _confirm(cfg: RobotConfig, ask: Callable[[str], str]) -> bool:
    prompt = (f"The robot '{cfg.name}' will turn and drive on its own (up to {cfg.base.max_linear_m_s} m/s). "
              "Clear the area and keep the stop button at hand. Type 'yes' to start: ")
    return user_says_yes(ask, prompt)


def real_run(*, config_path: Path, poi: str, assume_yes: bool, dry_plan: bool, out_dir: Path,
             echo: Callable[[str], None] | None, ask: Callable[[str], str], record: bool = True) -> dict[str, Any]:
    cfg = load_robot_config(config_path)
    pois, map_poses = poi_specs_from_config(cfg)
    if poi not in pois:
        known = ", ".join(sorted(pois)) or "none (add them under `pois:`)"
        raise ConfigError(str(config_path), "pois", poi, f"no POI of that name; known: {known}")
    clock = RealClock()
    run_dir = out_dir / time.strftime(f"run-{cfg.name}-%Y%m%d-%H%M%S")
    perception = make_perception(cfg, simulated=False)
    camera = make_camera(cfg)
    run_dir.mkdir(parents=True, exist_ok=True)  # only now: a run refused above leaves no empty folder

    if dry_plan:  # observe once and print the command; the base is never even opened
        with camera:
            frame = camera.read()
            sighting = perception.observe(frame, pois[poi])
        cv2.imwrite(str(run_dir / "view.png"), annotate(frame.color, sighting))
        if not sighting.found or sighting.observation is None:
            return {"outcome": "failed", "reason": sighting.reason, "run_dir": str(run_dir)}
        cmd = plan_path(sighting.observation, cfg.planner.optimal_ratio, mount=CameraMount.from_config(cfg.camera.mount),
                        method=cfg.planner.method, center=True)
        if echo:
            echo(cmd.describe())
        return {"outcome": "planned", "reason": "", "commands": [cmd.as_dict()], "run_dir": str(run_dir)}

    if not assume_yes and not _confirm(cfg, ask):
        return {"outcome": "failed", "reason": "not confirmed: the robot did not move", "run_dir": str(run_dir)}

    snapshots: list[Snapshot] = []
    result: dict[str, Any] = {"outcome": "failed", "reason": "the run did not start", "run_dir": str(run_dir)}
    ctx: AgentContext | None = None
    recorder = recorder_for(run_dir, record, cfg.camera.mount, real_time=True)
    try:
        base = make_base(cfg, clock)
        if recorder is not None:
            camera = RecordingCamera(camera, recorder, normals=cfg.perception.normal_source == "sim")
            base = RecordingBase(base, recorder, DiffDrive.from_config(cfg.base), clock.now)
        with RunLog(run_dir / "events.jsonl", clock.now, echo) as log, camera, base:
            log.event("start", poi=poi, config=cfg.source, depth=cfg.depth.source, method=cfg.planner.method,
                      base=cfg.base.driver)
            executor = Executor.from_config(base, clock, cfg)
            ctx = AgentContext(cfg=cfg, camera=camera, base=base, executor=executor, perception=perception,
                               pois=pois, log=log, target=poi, map_poses=map_poses, on_snapshot=snapshots.append)
            if recorder is not None:
                record_events(log, recorder, ctx, base)
            Agent(ctx).run()
    except BaseException as exc:
        result["reason"] = str(exc) or type(exc).__name__
        raise
    finally:  # written on every way out, so a failed or interrupted run still says what happened
        if ctx is not None:
            result.update(outcome=ctx.state.value, reason=ctx.reason, states=ctx.states, commands=ctx.commands,
                          relocalised_pose=ctx.relocalised_pose,
                          estimated_error=dict(zip(("m", "deg"), ctx.remaining_error)) if ctx.remaining_error else None)
        if recorder is not None:
            recorder.close()
            result["recording"] = recording_report(recorder)
        for snap in snapshots:
            cv2.imwrite(str(run_dir / f"{snap.label}.png"), annotate(snap.frame.color, snap.sighting))
        (run_dir / "result.json").write_text(json.dumps(result, indent=2))
    return result
