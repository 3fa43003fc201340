"""`gope hw`: first bring-up of a robot. `probe` only looks; `jog` moves a small amount after confirmation."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable

from agent.app.assembly import make_base
from agent.app.devices import BASE_DRIVERS
from agent.kernel.clock import RealClock
from agent.kernel.interfaces import DeviceError
from agent.app.robot_config import load_robot_config
from agent.app.consent import user_says_yes
from agent.executor import ExecutionFault, Executor

JOG_TURN_RAD = math.radians(10.0)
JOG_DRIVE_M = 0.1


def _serial_ports() -> list[dict[str, str]]:
    from serial.tools import list_ports

    return [{"device": p.device, "description": p.description or "", "hwid": p.hwid or ""}
            for p in sorted(list_ports.comports(), key=lambda p: p.device)]


def _oak_devices() -> dict[str, Any]:
    from drivers.cameras.oak import import_depthai

    try:
        dai = import_depthai()
    except DeviceError:
        return {"available": False, "note": "depthai not installed (pip install -e '.[oak]')", "devices": []}
    try:
        devices = [{"id": d.getDeviceId(), "name": d.name, "state": str(d.state)}
                   for d in dai.Device.getAllAvailableDevices()]
    except RuntimeError as exc:  # the USB / network backend failed: a report, not a traceback
        return {"available": True, "note": f"searching for OAK devices failed: {exc}", "devices": []}
    return {"available": True, "devices": devices}


def _probe_base(cfg) -> dict[str, Any]:
    probe_base = BASE_DRIVERS[cfg.base.driver].probe
    if probe_base is None:
        return {"driver": cfg.base.driver, "note": "simulated base: nothing to probe"}
    return probe_base(cfg.base)


def base_usable(report: dict[str, Any]) -> bool:
    """Whether `probe` found the configured base answering as configured."""
    base = report["base"]
    return "error" not in base and not base.get("missing_ids") and not base.get("wrong_model_ids")


def probe(config_path: Path) -> dict[str, Any]:
    cfg = load_robot_config(config_path)
    return {"config": str(config_path), "serial_ports": _serial_ports(), "base": _probe_base(cfg),
            "oak": _oak_devices() if cfg.camera.driver == "oak" else None}


def format_probe(report: dict[str, Any]) -> str:
    lines = [f"config: {report['config']}"]
    ports = report["serial_ports"]
    lines.append("serial ports: " + (", ".join(f"{p['device']} ({p['description']})" for p in ports)
                                     if ports else "none attached"))
    base = report["base"]
    if "error" in base:
        lines.append(f"base ({base['driver']} on {base.get('port')}): {base['error']}")
    elif base["driver"] == "dynamixel":
        servos = ", ".join(f"id {s['id']}: {s['model']}" for s in base["servos"]) or "no servo answered"
        lines.append(f"base (dynamixel on {base['port']} at {base['baud']} baud): {servos}")
        if base["missing_ids"]:
            lines.append(f"  missing configured ids: {base['missing_ids']} — check power, ids and baud rate")
        if base["wrong_model_ids"]:
            lines.append(f"  ids {base['wrong_model_ids']} are not the configured model {base['model']} — check "
                         "base.model and base.left_id / right_id")
    else:
        lines.append(f"base ({base['driver']}): " + ", ".join(f"{k} {v}" for k, v in base.items() if k != "driver"))
    oak = report["oak"]
    if oak is not None:
        lines.append("OAK: " + (oak.get("note") or (", ".join(d["id"] for d in oak["devices"]) or "no device found")))
    return "\n".join(lines)


def jog(config_path: Path, *, assume_yes: bool, ask: Callable[[str], str],
        echo: Callable[[str], None] | None) -> dict[str, Any]:
    cfg = load_robot_config(config_path)
    if not assume_yes:
        prompt = (f"'{cfg.name}' will turn {math.degrees(JOG_TURN_RAD):.0f}° left and drive {JOG_DRIVE_M} m "
                  "forward. Type 'yes' to move: ")
        if not user_says_yes(ask, prompt):
            return _jog_failed({"ok": False, "reason": "not confirmed: the robot did not move"}, echo)
    clock = RealClock()
    with make_base(cfg) as base:
        executor = Executor.from_config(base, clock, cfg)
        try:
            reports = [executor.rotate(JOG_TURN_RAD), executor.drive(JOG_DRIVE_M)]
        except ExecutionFault as fault:
            return _jog_failed({"ok": False, "reason": f"{fault.kind}: {fault}",
                                "odometry": list(executor.odometry.pose)}, echo)
    result = {"ok": True, "primitives": [r.as_dict() for r in reports], "odometry": list(executor.odometry.pose)}
    if echo:
        for r in reports:
            echo(f"{r.kind}: goal {r.goal:+.3f}, achieved {r.achieved:+.3f}, residual {r.residual:+.4f} "
                 f"in {r.duration_s:.2f} s")
        x, y, yaw = executor.odometry.pose
        echo(f"odometry: x {x:+.3f} m, y {y:+.3f} m, yaw {math.degrees(yaw):+.1f}°")
    return result


def _jog_failed(result: dict[str, Any], echo: Callable[[str], None] | None) -> dict[str, Any]:
    if echo:
        echo(f"jog: {result['reason']}")
    return result
