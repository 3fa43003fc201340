"""The on-disk template cache gives exactly what rendering gives, and renders anew when the world changes."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from agent.kernel.interfaces import Intrinsics
from mocks import sign_templates as st
from mocks.disk_cache import cache_dir
from mocks.renderer import Renderer
from mocks.world import load_world

TINY_WORLD = Path(__file__).resolve().parent.parent / "fixtures" / "tiny_street.yaml"


def test_cached_templates_are_the_rendered_ones_and_follow_the_world(tmp_path, monkeypatch):
    monkeypatch.setenv("GOPE_CACHE_DIR", str(tmp_path))
    world = load_world(TINY_WORLD)
    renderer = Renderer(world, Intrinsics.from_fov(640, 480, np.radians(70)))
    name = world.pois()[0].name
    rendered = st.sign_templates(world, renderer, name)
    first = st.cached_sign_templates(world, renderer, name)  # renders and stores
    assert len(list(cache_dir("templates").glob("*.npz"))) == 1
    again = st.cached_sign_templates(world, renderer, name)  # read back
    for a, b, c in zip(rendered, first, again, strict=True):
        assert np.array_equal(a, b) and np.array_equal(a, c)
    sign = world.sign(name)
    taller = dataclasses.replace(world, signs=tuple(dataclasses.replace(s, height_m=s.height_m * 1.5)
                                                    if s.name == sign.name else s for s in world.signs))
    st.cached_sign_templates(taller, Renderer(taller, renderer.intrinsics), name)
    assert len(list(cache_dir("templates").glob("*.npz"))) == 2  # another world, another entry


def test_a_scene_read_from_disk_renders_exactly_as_a_generated_one(tmp_path, monkeypatch):
    from mocks import renderer as rd

    monkeypatch.setenv("GOPE_CACHE_DIR", str(tmp_path))
    world = load_world(TINY_WORLD)
    k = Intrinsics.from_fov(320, 240, np.radians(70))
    rd._prepare.cache_clear()
    generated = Renderer(world, k, cache_scene=False)
    assert not (tmp_path / "scenes").exists()  # throw-away worlds are not kept
    Renderer(world, k)  # generates and stores
    rd._prepare.cache_clear()
    from_disk = Renderer(world, k)
    assert len(list(cache_dir("scenes").glob("*.npz"))) == 1
    node = world.start_grid.nodes()[0]
    a = generated.render(node[0], node[1], 1.2, 0.3, noise=False)
    b = from_disk.render(node[0], node[1], 1.2, 0.3, noise=False)
    assert np.array_equal(a.color, b.color) and np.array_equal(a.depth_m, b.depth_m, equal_nan=True)
    rd._prepare.cache_clear()


def test_a_kind_keeps_its_most_recently_used_files_under_its_size_cap(tmp_path, monkeypatch):
    import os

    from mocks import disk_cache

    monkeypatch.setenv("GOPE_CACHE_DIR", str(tmp_path))
    block = {"a": np.zeros(1000, np.uint8)}
    paths = [disk_cache.cache_path("scenes", i, code=()) for i in range(4)]
    for i, path in enumerate(paths[:3]):
        disk_cache.store_arrays(path, block)
        os.utime(path, (1000 + i, 1000 + i))  # stored one after another
    monkeypatch.setattr(disk_cache, "MAX_KIND_BYTES", 3 * paths[0].stat().st_size)
    assert disk_cache.load_arrays(paths[0]) is not None  # used again: now the most recent
    disk_cache.store_arrays(paths[3], block)
    left = sorted(p.name for p in cache_dir("scenes").glob("*.npz"))
    assert left == sorted(p.name for p in (paths[0], paths[2], paths[3]))  # the least recently used went
