"""Simulated cameras on the simulated base: render the street from the camera's true pose.

The camera's world pose is the base's TRUE pose (not its odometry) composed with the mount, so what the agent sees
follows where the robot really is. `MockCamera` returns the renderer's true z-depth and normals, standing in for the
simulator's ground-truth depth; `MockStereoCamera` renders a rectified pair and matches it (mocks.stereo), so its
depth has the holes and errors of real stereo. Both keep the last ground-truth render (with the sign views) in
`last_render` for evaluation and annotation.
"""

from __future__ import annotations

from typing import Callable

from agent.kernel.clock import Clock
from agent.kernel.camera_config import Mount
from agent.kernel.poses import compose
from agent.kernel.interfaces import DeviceContext, DeviceError, Frame, Intrinsics
from mocks.renderer import Render, Renderer
from mocks.stereo import StereoMatcher

PoseSource = Callable[[], tuple[float, float, float]]
# The renderer seeds a frame's exposure and noise by its frame index; each camera seed owns a disjoint block of
# indices, so cameras with different seeds sharing one renderer see different noise.
FRAMES_PER_SEED = 1 << 32


def camera_world_pose(base_x_m: float, base_y_m: float, base_yaw_rad: float,
                      mount: Mount) -> tuple[float, float, float, float]:
    """(x_m, y_m, z_m, yaw_rad) of the camera in the world, from the base pose and the camera mount."""
    x, y, yaw = compose((base_x_m, base_y_m, base_yaw_rad), (mount.x_m, mount.y_m, mount.yaw_rad))
    return x, y, mount.z_m, yaw


class MockCamera(DeviceContext):
    """A colour camera with the simulator's true depth and normals. Each read is a new frame: new seeded noise."""

    def __init__(self, renderer: Renderer, pose_source: PoseSource, mount: Mount, clock: Clock,
                 seed: int = 0) -> None:
        if not 0 <= seed < FRAMES_PER_SEED:
            raise ValueError(f"{type(self).__name__}: seed={seed} must be in [0, 2**32)")
        self._renderer = renderer
        self._pose_source = pose_source
        self._mount = mount
        self._clock = clock
        self._frame_index = seed * FRAMES_PER_SEED
        self._connected = False
        self.last_render: Render | None = None

    @property
    def intrinsics(self) -> Intrinsics:
        return self._renderer.intrinsics

    def connect(self) -> None:
        self._connected = True

    def close(self) -> None:
        self._connected = False

    def read(self) -> Frame:
        if not self._connected:
            raise DeviceError(f"{type(self).__name__}: read() while not connected (before connect() or after "
                              "close()); use the camera as a context manager")
        pose = camera_world_pose(*self._pose_source(), self._mount)
        stamp_s = self._clock.now()
        frame = self._capture(pose, stamp_s, self._frame_index)
        self._frame_index += 1
        return frame

    def _capture(self, pose: tuple[float, float, float, float], stamp_s: float, frame_index: int) -> Frame:
        render = self._renderer.render(*pose, noise=True, frame_index=frame_index)
        self.last_render = render
        return Frame(render.color, self.intrinsics, stamp_s, depth_m=render.depth_m, normals=render.normals)


class MockStereoCamera(MockCamera):
    """A stereo camera: depth from semi-global matching on a rendered rectified pair, no normals."""

    def __init__(self, renderer: Renderer, pose_source: PoseSource, mount: Mount, clock: Clock,
                 baseline_m: float, seed: int = 0, matcher: StereoMatcher | None = None) -> None:
        super().__init__(renderer, pose_source, mount, clock, seed)
        self.baseline_m = baseline_m
        self.matcher = matcher or StereoMatcher(renderer.intrinsics, baseline_m)

    def _capture(self, pose: tuple[float, float, float, float], stamp_s: float, frame_index: int) -> Frame:
        left, right_color = self._renderer.render_stereo(*pose, baseline_m=self.baseline_m, noise=True,
                                                         frame_index=frame_index)
        self.last_render = left
        return Frame(left.color, self.intrinsics, stamp_s, depth_m=self.matcher.depth(left.color, right_color))
