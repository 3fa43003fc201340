"""SE(2) helpers of the kernel: a pose expressed in another's frame composes back to itself."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent.kernel.poses import compose, relative, wrap_angle


@pytest.mark.parametrize("seed", range(5))
def test_relative_is_the_inverse_of_compose(seed):
    rng = np.random.default_rng(seed)
    a = (*rng.uniform(-50, 50, 2), rng.uniform(-math.pi, math.pi))
    b = (*rng.uniform(-50, 50, 2), rng.uniform(-math.pi, math.pi))
    x, y, yaw = compose(a, relative(a, b))
    assert (x, y) == pytest.approx(b[:2], abs=1e-9) and wrap_angle(yaw - b[2]) == pytest.approx(0.0, abs=1e-12)


def test_relative_of_a_pose_ahead_and_turned():
    # 2 m ahead of a robot facing +y, turned 90 degrees more: (2, 0, 90 deg) in its frame
    assert relative((1.0, 1.0, math.pi / 2), (1.0, 3.0, math.pi)) == pytest.approx((2.0, 0.0, math.pi / 2))
