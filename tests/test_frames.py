"""law.frames: angle wrapping, heading errors (the compiled kernels and their ufuncs), frames."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from furniture_dsm.law import (body_to_map_twist, heading_error, map_to_body_twist, points_to_map, quaternion_yaw,
                               wrap_angle)
from furniture_dsm.law.frames import heading_error_kernel, wrap


@pytest.mark.parametrize("angle, wrapped", [
    (0.0, 0.0), (np.pi, np.pi), (-np.pi, np.pi), (3 * np.pi, np.pi), (-3 * np.pi / 2, np.pi / 2),
    (-np.pi - 0.1, np.pi - 0.1), (np.pi + 0.1, -np.pi + 0.1), (-7.0, -7.0 + 2 * np.pi),
])
def test_wrap_angle(angle, wrapped):
    assert wrap_angle(angle) == pytest.approx(wrapped)
    assert wrap(angle) == pytest.approx(wrapped)  # the kernel the law calls
    assert isinstance(wrap_angle(angle), float)
    assert wrap_angle(np.array([angle, angle]))[1] == pytest.approx(wrapped)


def test_heading_error_across_pi():
    # 3.1 rad to -3.1 rad is a 0.083 rad turn counter-clockwise, not 6.2 rad
    assert heading_error(3.1, -3.1) == pytest.approx(2 * np.pi - 6.2)
    assert heading_error(-3.1, 3.1) == pytest.approx(-(2 * np.pi - 6.2))
    # pi-symmetric: a bed at yaw 0 is already at goal yaw pi
    assert heading_error(0.0, np.pi, symmetric=True) == pytest.approx(0.0)
    assert heading_error(0.0, 2.0, symmetric=True) == pytest.approx(2.0 - np.pi)
    assert heading_error_kernel(0.0, 2.0, True) == pytest.approx(2.0 - np.pi)
    assert np.allclose(heading_error(np.zeros(2), [2.0, 2.0], [True, False]), [2.0 - np.pi, 2.0])


@given(st.floats(-50, 50), st.floats(-50, 50))
def test_heading_error_range(a, b):
    e = heading_error(a, b)
    assert -np.pi < e <= np.pi + 1e-12
    assert np.cos(e) == pytest.approx(np.cos(b - a), abs=1e-9)
    s = heading_error(a, b, symmetric=True)
    assert -np.pi / 2 - 1e-12 <= s <= np.pi / 2 + 1e-12
    assert heading_error_kernel(a, b, False) == e


def test_points_to_map():
    out = points_to_map(np.array([[1.0, 2.0, np.pi / 2]]), np.array([[[0.4, 0.0], [np.nan, np.nan]]]))
    assert np.allclose(out[0, 0], [1.0, 2.4])
    assert np.all(np.isnan(out[0, 1]))


def test_twist_frames():
    t = np.array([[1.0, 0.0, 0.3]])
    m = body_to_map_twist(t, np.pi / 2)
    assert np.allclose(m, [[0.0, 1.0, 0.3]])
    assert np.allclose(map_to_body_twist(m, np.pi / 2), t)


class _Q:
    def __init__(self, x, y, z, w):
        self.x, self.y, self.z, self.w = x, y, z, w


@pytest.mark.parametrize("yaw", [0.0, 0.5, -2.0, np.pi, -np.pi + 1e-9])
def test_quaternion_yaw(yaw):
    q = _Q(0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    assert quaternion_yaw(q) == pytest.approx(wrap_angle(yaw))
    scaled = _Q(0.0, 0.0, 2 * q.z, 2 * q.w)  # not unit: same angle
    assert quaternion_yaw(scaled) == pytest.approx(wrap_angle(yaw))
