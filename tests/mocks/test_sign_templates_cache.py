"""The on-disk template cache gives exactly what rendering gives, and renders anew when the world changes."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from agent.kernel.interfaces import Intrinsics
from mocks import sign_templates as st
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
    assert len(list(st.cache_dir().glob("*.npz"))) == 1
    again = st.cached_sign_templates(world, renderer, name)  # read back
    for a, b, c in zip(rendered, first, again, strict=True):
        assert np.array_equal(a, b) and np.array_equal(a, c)
    sign = world.sign(name)
    taller = dataclasses.replace(world, signs=tuple(dataclasses.replace(s, height_m=s.height_m * 1.5)
                                                    if s.name == sign.name else s for s in world.signs))
    st.cached_sign_templates(taller, Renderer(taller, renderer.intrinsics), name)
    assert len(list(st.cache_dir().glob("*.npz"))) == 2  # another world, another entry
