"""The sign's image height as perception measures it (text ink height x the POI's template ratio), in both simulated
streets, against the renderer's truth: f_y * H / Z, H the world's sign height and Z the sign centre's z-depth.

For lettering without a board (arcade_sim's "Happy Yoga" and "Cinema") the sign's height is the world's rectangle
(its letters drawn in it as on a board): no edge of it shows, so its templates are cropped to it
(mocks.sign_templates) and the ratio reads the crop's edges as the sign's.
"""

from __future__ import annotations

import math

import pytest

from agent.app.robot_config import DEFAULT_ROBOT_CONFIG, DEFAULT_WORLD, WORLD_DIR, load_robot_config
from agent.kernel.interfaces import Frame
from mocks.sign_templates import MIN_VISIBLE_FRACTION  # a sign cut by the image or hidden measures something else
from mocks.world import load_world, optimal_distance_m

# the first street's boards are checked in the slow run (its heights were right before lettering was fixed)
WORLDS = (pytest.param(DEFAULT_WORLD, marks=pytest.mark.slow, id="kwanjeong_sim"),
          pytest.param(WORLD_DIR / "arcade_sim.yaml", id="arcade_sim"))


@pytest.fixture(scope="module", params=WORLDS)
def sim(request):
    from agent.app.dry_run import SimSetup

    return SimSetup.build(load_robot_config(DEFAULT_ROBOT_CONFIG), load_world(request.param))


def _height_error(sim, name: str, distance_m: float, angle_deg: float) -> float | None:
    """The measured sign height's relative error in the frame from `distance_m` on a line `angle_deg` off the
    sign's normal, facing its centre; None where the sign is not fully in view or not matched."""
    sign = sim.world.sign(name)
    heading = sign.normal_yaw_rad + math.radians(angle_deg)
    x, y = sign.x_m + distance_m * math.cos(heading), sign.y_m + distance_m * math.sin(heading)
    render = sim.renderer.render(x, y, sim.cfg.camera.mount.z_m, heading + math.pi, noise=True)
    view = render.sign(name)
    if view is None or view.visible_fraction < MIN_VISIBLE_FRACTION:
        return None
    sighting = sim.perception.observe(Frame(render.color, sim.intrinsics, 0.0, depth_m=render.depth_m),
                                      sim.pois[name])
    if sighting.observation is None:
        return None
    truth_px = sim.intrinsics.fy * sign.height_m / view.center_z_depth_m
    return sighting.observation.height_ratio * sim.intrinsics.height / truth_px - 1.0


def _bound(sim, name: str, share_of_tolerance: float) -> float:
    """The relative height error that moves the planned stop (z-depth x measured / optimal ratio, so its error is
    the ratio's times the optimal distance) by `share_of_tolerance` of the agent's DONE tolerance."""
    k = sim.intrinsics
    distance = optimal_distance_m(sim.world.sign(name).height_m, k.fy, k.height, sim.cfg.planner.optimal_ratio)
    return share_of_tolerance * sim.cfg.agent.done_tolerance_m / distance


def test_every_poi_is_its_height_at_its_optimal_viewpoint(sim):
    """Standing where the sign should be 10 % of the image high, it is measured so within half the DONE tolerance
    of the stop (the board-less lettering of arcade_sim was 27 and 35 % too tall, its robot stopping 1.5 m short)."""
    k = sim.intrinsics
    for name in sim.pois:
        distance = optimal_distance_m(sim.world.sign(name).height_m, k.fy, k.height, sim.cfg.planner.optimal_ratio)
        error = _height_error(sim, name, distance, 0.0)
        assert error is not None, f"{name} not measured at its optimal viewpoint"
        assert abs(error) <= _bound(sim, name, 0.5), (name, error)


@pytest.mark.slow
def test_every_poi_is_its_height_nearer_farther_and_at_an_angle(sim):
    """Nearer, farther and 25 degrees either side of the normal, wherever the whole sign is in view: within the
    DONE tolerance of the stop planned from there."""
    k = sim.intrinsics
    measured = 0
    for name in sim.pois:
        distance = optimal_distance_m(sim.world.sign(name).height_m, k.fy, k.height, sim.cfg.planner.optimal_ratio)
        for scale, angle in ((0.75, 0.0), (1.3, 0.0), (1.0, -25.0), (1.0, 25.0)):
            error = _height_error(sim, name, scale * distance, angle)
            if error is not None:
                measured += 1
                assert abs(error) <= _bound(sim, name, 1.0), (name, scale, angle, error)
    assert measured >= 2 * len(sim.pois)  # most views see the whole sign


def test_templates_of_lettering_span_the_sign_and_of_boards_more(sim):
    """A board-less sign's templates are cropped to its rows at its centre's column: f_y * H / d rows from every
    angle (the camera on a circle of radius d around the centre, facing it), to the nearest row; a board's keep
    some surround, so its edges show."""
    k = sim.intrinsics
    for name, poi in sim.pois.items():
        height_m = sim.world.sign(name).height_m
        rows = k.fy * height_m / optimal_distance_m(height_m, k.fy, k.height)
        for template in poi.templates:
            if sim.world.sign(name).board:
                assert template.shape[0] > rows + 1, name
            else:
                assert abs(template.shape[0] - rows) <= 0.5, name
