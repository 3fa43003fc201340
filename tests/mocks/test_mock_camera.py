"""Mock cameras: frames rendered from the base's true pose composed with the mount, with truth or stereo depth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent.kernel.clock import SimClock
from agent.app.robot_config import DEFAULT_WORLD
from agent.kernel.camera_config import Mount
from agent.kernel.interfaces import DeviceError, Intrinsics
from mocks.mock_camera import MockCamera, MockStereoCamera
from mocks.renderer import Renderer
from mocks.world import load_world

INTR = Intrinsics.from_fov(640, 480, math.radians(70))
# In front of the CU sign (centre (9.3, 10.0), facade facing -y), 6 m back, facing it.
BASE_POSE = (9.3, 4.0, math.pi / 2)


@pytest.fixture(scope="module")
def world():
    return load_world(DEFAULT_WORLD)


@pytest.fixture(scope="module")
def renderer(world):
    return Renderer(world, INTR, seed=0)


def fixed_pose(pose=BASE_POSE):
    return lambda: pose


def se2(x: float, y: float, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, x], [s, c, y], [0.0, 0.0, 1.0]])


def expected_camera_pose(base, mount: Mount) -> tuple[float, float, float, float]:
    """World pose of the camera as the product of homogeneous transforms world<-base<-camera."""
    t = se2(*base) @ se2(mount.x_m, mount.y_m, mount.yaw_rad)
    return float(t[0, 2]), float(t[1, 2]), mount.z_m, math.atan2(t[1, 0], t[0, 0])


def sign_column(renderer_pose, sign, intr: Intrinsics = INTR) -> float:
    """Image column of the sign centre for a camera at (x, y, z, yaw): u = cx - fx * left / forward."""
    x, y, _, yaw = renderer_pose
    dx, dy = sign.x_m - x, sign.y_m - y
    forward = dx * math.cos(yaw) + dy * math.sin(yaw)
    left = -dx * math.sin(yaw) + dy * math.cos(yaw)
    return intr.cx - intr.fx * left / forward


def box_center_column(render, name: str) -> float:
    x0, _, x1, _ = render.sign(name).box
    return (x0 + x1 - 1) / 2.0


def test_frame_carries_the_true_depth_and_normals_at_the_mount_composed_pose(renderer):
    mount = Mount(x_m=0.3, y_m=-0.2, yaw_deg=12.0, z_m=1.1)
    base = (9.0, 3.5, 1.4)
    clock = SimClock(start_s=12.5)
    with MockCamera(renderer, fixed_pose(base), mount, clock) as cam:
        frame = cam.read()
    truth = renderer.render(*expected_camera_pose(base, mount), noise=False)
    np.testing.assert_array_equal(frame.depth_m, truth.depth_m)
    np.testing.assert_array_equal(frame.normals, truth.normals)
    assert frame.stamp_s == 12.5
    assert frame.intrinsics == INTR
    assert frame.color.dtype == np.uint8 and frame.color.shape == (480, 640, 3)
    assert np.allclose(cam.last_render.camera_pose, expected_camera_pose(base, mount))
    np.testing.assert_array_equal(cam.last_render.depth_m, frame.depth_m)


def test_mount_yaw_and_offset_move_the_sign_by_the_predicted_columns(renderer, world):
    sign = world.sign("CU")
    columns = {}
    for label, mount in (("plain", Mount()), ("yawed", Mount(yaw_deg=8.0)), ("shifted", Mount(y_m=0.5))):
        with MockCamera(renderer, fixed_pose(), mount, SimClock()) as cam:
            cam.read()
            columns[label] = box_center_column(cam.last_render, "CU")
            predicted = sign_column(expected_camera_pose(BASE_POSE, mount), sign)
            assert columns[label] == pytest.approx(predicted, abs=1.5)
    # Turning the camera left moves the sign right in the image; so does moving the camera left.
    assert columns["yawed"] - columns["plain"] > 50
    assert columns["shifted"] - columns["plain"] > 30


def test_camera_follows_the_pose_source(renderer):
    poses = iter([BASE_POSE, (BASE_POSE[0] + 1.0, BASE_POSE[1], BASE_POSE[2])])
    with MockCamera(renderer, lambda: next(poses), Mount(), SimClock()) as cam:
        cam.read()
        first = box_center_column(cam.last_render, "CU")
        cam.read()
        second = box_center_column(cam.last_render, "CU")
    # The base moved 1 m right (its heading is +y, +x is to its right): the sign moves left by fx * 1 / 6 px.
    assert first - second == pytest.approx(INTR.fx * 1.0 / 6.0, abs=1.5)


def test_noise_is_fresh_per_frame_and_reproducible_per_seed(renderer):
    def two_frames(seed):
        with MockCamera(renderer, fixed_pose(), Mount(), SimClock(), seed=seed) as cam:
            return cam.read(), cam.read()

    a1, a2 = two_frames(0)
    b1, b2 = two_frames(0)
    c1, _ = two_frames(1)
    np.testing.assert_array_equal(a1.color, b1.color)
    np.testing.assert_array_equal(a2.color, b2.color)
    assert not np.array_equal(a1.color, a2.color)
    assert not np.array_equal(a1.color, c1.color)
    np.testing.assert_array_equal(a1.depth_m, a2.depth_m)


def test_read_needs_a_connection(renderer):
    cam = MockCamera(renderer, fixed_pose(), Mount(), SimClock())
    with pytest.raises(DeviceError, match="not connected"):
        cam.read()
    with cam:
        cam.read()
    with pytest.raises(DeviceError, match="not connected"):
        cam.read()
    with pytest.raises(ValueError, match="seed"):
        MockCamera(renderer, fixed_pose(), Mount(), SimClock(), seed=-1)


def test_stereo_camera_depth_is_matched_not_copied(renderer):
    clock = SimClock(start_s=3.0)
    with MockStereoCamera(renderer, fixed_pose(), Mount(), clock, baseline_m=0.075) as cam:
        frame = cam.read()
    truth = cam.last_render.depth_m
    assert frame.normals is None and frame.stamp_s == 3.0
    np.testing.assert_array_equal(frame.color, cam.last_render.color)
    assert not np.array_equal(frame.depth_m, truth)
    assert not np.any(np.isnan(frame.depth_m)) and not np.any(frame.depth_m <= 0)
    in_range = (truth >= 2.0) & (truth <= 10.0) & np.isfinite(frame.depth_m)
    assert np.mean(in_range) > 0.4
    rel = np.abs(frame.depth_m[in_range] - truth[in_range]) / truth[in_range]
    assert np.median(rel) < 0.05
    # The stereo pair is rendered from the camera pose: the sign's stereo depth matches its true distance, 6 m.
    view = cam.last_render.sign("CU")
    x0, y0, x1, y1 = view.box
    assert np.median(frame.depth_m[y0:y1, x0:x1]) == pytest.approx(6.0, rel=0.03)
