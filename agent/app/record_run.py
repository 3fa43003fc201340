"""Records a run as it happens into `run.mcap` (`agent.app.recording`), without the brain knowing.

The camera and the base are wrapped (each frame read, each wheel command and reading is recorded on its way
through), and a run-log listener records every event, the detections of each observation and each planned path.
The wrappers pass everything else to the device, so the safe stop on exit is the device's own.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable

from agent.app.recording import RunRecorder
from agent.geometry import PathCommand, apply_path
from agent.kernel.interfaces import Frame, WheelState
from agent.kernel.poses import compose
from agent.kernel.wheel_base import DiffDrive
from agent.kinematics import Odometry

RECORDING_NAME = "run.mcap"
DEFAULT_MAX_BYTES = 2 << 30  # camera frames stop at 2 GiB; the other topics go on
# /odom, /tf and /sim/true_pose at most this often while the wheels turn (the executor reads them at 50 Hz; each
# message costs the writer ~0.4 ms of Python), and always at each start and stop, so a pose at rest is recorded.
ODOMETRY_RATE_HZ = 25.0


class _Passthrough:
    """A device wrapper: everything it does not record goes to the device, whose context (the safe stop on exit)
    is the wrapper's."""

    inner: Any

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def __enter__(self):
        self.inner.__enter__()
        return self

    def __exit__(self, *exc_info) -> None:
        self.inner.__exit__(*exc_info)


class RecordingCamera(_Passthrough):
    """A camera whose frames (colour, and depth where the frame has it) are recorded as read; the simulator's
    per-pixel normals (3.7 MB a frame at 640x480) only with `normals`, when the run's normal source reads them."""

    def __init__(self, camera, recorder: RunRecorder, *, normals: bool) -> None:
        self.inner, self.recorder, self.normals = camera, recorder, normals

    def read(self) -> Frame:
        frame = self.inner.read()
        k = frame.intrinsics
        self.recorder.camera(frame.stamp_s, frame.color, k.fx, k.fy, k.cx, k.cy)
        if frame.depth_m is not None:
            self.recorder.depth(frame.stamp_s, frame.depth_m)
        if self.normals and frame.normals is not None:
            self.recorder.normals(frame.stamp_s, frame.normals)
        return frame


class RecordingBase(_Passthrough):
    """A base whose commands (/cmd_vel) and readings (/odom, /tf; the true pose in the simulator) are recorded."""

    def __init__(self, base, recorder: RunRecorder, drive: DiffDrive, now: Callable[[], float],
                 true_pose: Callable[[], tuple[float, float, float]] | None = None) -> None:
        self.inner, self.recorder, self.drive, self.now, self.true_pose = base, recorder, drive, now, true_pose
        self.odometry = Odometry(drive)
        self._recorded_s = -math.inf
        self._was_moving = False

    def set_wheel_velocities(self, left_rad_s: float, right_rad_s: float) -> None:
        self.inner.set_wheel_velocities(left_rad_s, right_rad_s)
        self.recorder.cmd_vel(self.now(), *self.drive.body_velocity(left_rad_s, right_rad_s))

    def read_wheels(self) -> WheelState:
        wheels = self.inner.read_wheels()
        x, y, yaw = self.odometry.update(wheels)  # every reading integrated, whichever are recorded
        moving = wheels.left_rad_s != 0.0 or wheels.right_rad_s != 0.0
        due = wheels.stamp_s - self._recorded_s >= 1.0 / ODOMETRY_RATE_HZ - 1e-6  # stamps are sums of floats
        if due or moving != self._was_moving:
            self._recorded_s, self._was_moving = wheels.stamp_s, moving
            self.recorder.odometry(wheels.stamp_s, x, y, yaw,
                                   *self.drive.body_velocity(wheels.left_rad_s, wheels.right_rad_s))
            if self.true_pose is not None:
                self.recorder.true_pose(wheels.stamp_s, *self.true_pose())
        return wheels


def record_events(log, recorder: RunRecorder, ctx, base: RecordingBase) -> None:
    """Every run-log event to /gope/events and /rosout (those logged before this call too); each observation's
    boxes to /camera/annotations; each plan as a path and a viewpoint in the odometry frame."""
    def on_event(record: dict[str, Any]) -> None:
        t = record["t_s"]
        recorder.event(t, record["event"], record.get("message", ""), record)
        sighting = ctx.sighting
        if record["event"] == "observation" and sighting is not None and ctx.last_frame is not None:
            boxes = [b.quad.tolist() for b in sighting.boxes]
            labels = [b.text for b in sighting.boxes]
            matched = next((i for i, b in enumerate(sighting.boxes) if sighting.match is not None
                            and b is sighting.match.box), None)
            recorder.detections(ctx.last_frame.stamp_s, boxes, labels, matched)  # the frame's stamp: viewers pair them
        if record["event"] == "plan" and isinstance(ctx.plan, PathCommand):
            poses = planned_poses(base.odometry.pose, ctx.plan)
            recorder.path(t, poses)
            recorder.viewpoint(t, *compose(poses[-1], (ctx.cfg.camera.mount.x_m, ctx.cfg.camera.mount.y_m,
                                                       ctx.cfg.camera.mount.yaw_rad)))
    for record in log.events:
        recorder.event(record["t_s"], record["event"], record.get("message", ""), record)
    log.listeners.append(on_event)


def planned_poses(pose: tuple[float, float, float], cmd: PathCommand) -> list[tuple[float, float, float]]:
    """Base poses along turn1 / drive / turn2 from `pose` (the centring turn was done before the path was
    planned)."""
    x, y, yaw = pose
    rest = replace(cmd, center_turn=0.0)
    return [pose, (x, y, yaw + cmd.turn1), apply_path(pose, replace(rest, turn2=0.0)), apply_path(pose, rest)]


def recorder_for(run_dir: Path | None, record: bool, mount, *, real_time: bool) -> RunRecorder | None:
    """The run's recorder (None when not recording), with the camera mount as the static transform. In real time
    a full queue drops (the control loop never waits for the disk); on a simulated clock it waits."""
    if run_dir is None or not record:
        return None
    run_dir.mkdir(parents=True, exist_ok=True)
    recorder = RunRecorder(run_dir / RECORDING_NAME, max_bytes=DEFAULT_MAX_BYTES, wait_when_full=not real_time)
    recorder.static_camera_mount(0.0, mount.x_m, mount.y_m, mount.z_m, math.radians(mount.yaw_deg))
    return recorder


def recording_report(recorder: RunRecorder) -> dict[str, Any]:
    return {"file": RECORDING_NAME, "bytes": recorder.bytes_written, "dropped": recorder.dropped,
            "capped": recorder.capped}
