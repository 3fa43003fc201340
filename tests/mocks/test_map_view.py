"""The top-down map: any world the validator accepts fits a picture of bounded size, labels never cover one another,
and a dashed path drawn over another leaves that one showing."""

from __future__ import annotations

import itertools
import math

import numpy as np

from mocks.map_view import MAX_SIDE_PX, LabelPlacer, MapView, overlap
from mocks.world import MAX_COORDINATE_M, World, world_from_data


def world(facades: list[tuple[tuple[float, float], tuple[float, float]]], signs: list[dict] = ()) -> World:
    return world_from_data({
        "name": "map test",
        "facades": [{"name": f"f{i}", "start": list(a), "end": list(b), "height_m": 6.0}
                    for i, (a, b) in enumerate(facades)],
        "signs": list(signs),
        "walkable_area": [[-1, -1], [1, -1], [1, 1], [-1, 1]],
        "start_grid": {"origin": [0.0, 0.0], "spacing_m": 1.0, "count_x": 1, "count_y": 1},
    }, "test")


def test_a_world_kilometres_across_is_drawn_at_most_max_side_px():
    edge = MAX_COORDINATE_M
    far = world([((-edge, edge - 20), (-edge + 20, edge - 20)), ((edge - 20, -edge), (edge, -edge))])
    view = MapView(far)
    img = view.draw()
    assert img.shape[:2] == (view.height, view.width) and max(img.shape[:2]) == MAX_SIDE_PX
    assert view.px_per_m < 0.1
    for x, y in [(-edge, edge - 20), (edge, -edge)]:
        u, v = view.to_px(x, y)
        assert 0 <= u < view.width and 0 <= v < view.height
    view.draw_pose(img, 0.0, 0.0, 0.0, (0, 0, 200), "start")
    view.draw_path(img, [(0, 0), (5000, 0), (5000, 5000)], (255, 0, 0), dashed=True)
    view.draw_fov(img, 0.0, 0.0, 0.0, math.radians(70), 6.0, (0, 0, 200))
    assert (img[view.to_px(0, 0)[1], :] != img[0, 0]).any()


def test_a_small_world_keeps_its_pixels_a_metre():
    view = MapView(world([((0, 5), (10, 5))]), px_per_m=20)
    assert view.px_per_m == 20 and (view.width, view.height) == (300, 200)  # 11 m x 6 m and 2 m around


def test_labels_of_points_close_together_do_not_overlap():
    view = MapView(world([((-10, 5), (10, 5))]), px_per_m=20)
    img = view.draw()
    labels = ["optimal viewpoint", "start", "true", "odometry", "measuring leg", "relocalised", "final"]
    for i, label in enumerate(labels):  # within 15 cm of each other, as at the end of a good run
        view.draw_pose(img, 0.02 * i, 0.01 * i, 0.3 * i, (0, 0, 200), label)
    view.draw_cross(img, 0.05, 0.05, (0, 0, 255), "drove into f0")
    boxes = view.placer.labels
    assert len(boxes) == len(labels) + 1
    assert not any(overlap(a, b) for a, b in itertools.combinations(boxes, 2))
    assert all(0 <= x0 and 0 <= y0 and x1 <= view.width and y1 <= view.height for x0, y0, x1, y1 in boxes)


def test_sign_labels_on_a_crowded_facade_do_not_overlap():
    signs = [{"name": f"Shop {i}", "text": f"S{i}", "facade": "f0", "along_m": 0.5 + 1.0 * i,
              "center_height_m": 2.6, "width_m": 0.9, "height_m": 0.5, "poi": i % 2 == 0} for i in range(8)]
    view = MapView(world([((-4, 5), (4, 5))], signs), px_per_m=20)
    view.draw()
    assert len(view.placer.labels) == 8
    assert not any(overlap(a, b) for a, b in itertools.combinations(view.placer.labels, 2))


def test_a_label_stays_where_it_belongs_when_nothing_is_in_the_way():
    placer = LabelPlacer(200, 100)
    assert placer.place((10, 10, 50, 20)) == (10, 10, 50, 20)
    moved = placer.place((12, 12, 52, 22))
    assert moved != (12, 12, 52, 22) and not overlap(moved, (10, 10, 50, 20))
    assert placer.place((-5, 0, 20, 10))[0] >= 0  # not off the picture


def test_a_dashed_path_over_another_leaves_it_showing():
    view = MapView(world([((0, 5), (10, 5))]), px_per_m=20)
    img = view.draw()
    view.draw_path(img, [(1, 0), (9, 0)], (0, 0, 230), 3)
    view.draw_path(img, [(1, 0), (9, 0)], (255, 120, 0), 2, dashed=True)
    row = img[view.to_px(0, 0)[1], view.to_px(1, 0)[0]:view.to_px(9, 0)[0]].astype(float)
    red, blue = (np.linalg.norm(row - colour, axis=1) < 60 for colour in ((0, 0, 230), (255, 120, 0)))
    assert 0.3 < red.mean() < 0.7 and 0.3 < blue.mean() < 0.7
