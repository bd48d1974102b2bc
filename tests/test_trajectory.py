"""Speed profiles and path validation."""
from __future__ import annotations

import math

import numpy as np
import pytest

from dimopt_ros.core.errors import DimoptError, InvalidParameterError
from dimopt_ros.core.objective import trapezoid_weights
from dimopt_ros.core.trajectory import PathSpec, make_path


def test_triangular_profile_by_duration():
    path = make_path(PathSpec((1, 0, 1), (1, 2, 1), duration=2.0, samples=1001))
    speed = np.linalg.norm(path.velocities, axis=1)
    assert path.times[0] == 0.0 and path.times[-1] == 2.0
    np.testing.assert_allclose(path.positions[[0, -1]], [[1, 0, 1], [1, 2, 1]], atol=1e-15)
    assert speed[0] == speed[-1] == 0.0
    assert speed.max() == pytest.approx(2.0)          # 2 L / T at the midpoint
    assert np.sum(trapezoid_weights(path.times) * speed) == pytest.approx(2.0, rel=1e-6)
    acc = path.accelerations[:, 1]
    assert np.all(acc[path.times < 1.0] == pytest.approx(4 * 2 / 4))
    assert np.all(acc[path.times > 1.0] == pytest.approx(-2.0))


def test_triangular_profile_by_peak_speed():
    spec = PathSpec((1, 0, 0), (1, 0, 3), peak_speed=1.5)
    T, v, A = spec.timing()
    assert (T, v, A) == pytest.approx((4.0, 1.5, 0.75))


def test_trapezoidal_profile_cruises_at_peak_speed():
    spec = PathSpec((1, 0, 0), (3, 0, 0), profile='trapezoidal', peak_speed=1.0,
                    acceleration=2.0, samples=2001)
    T, v, A = spec.timing()
    assert T == pytest.approx(2.0 + 0.5)
    path = make_path(spec)
    speed = np.linalg.norm(path.velocities, axis=1)
    assert speed.max() == pytest.approx(1.0)
    cruise = (path.times > 0.5) & (path.times < 2.0)
    assert np.allclose(speed[cruise], 1.0)
    assert np.sum(trapezoid_weights(path.times) * speed) == pytest.approx(2.0, rel=1e-6)
    by_duration = PathSpec((1, 0, 0), (3, 0, 0), profile='trapezoidal', duration=T,
                           acceleration=2.0)
    assert by_duration.timing() == pytest.approx((T, v, A))


def test_trapezoid_that_cannot_reach_its_speed_is_triangular():
    spec = PathSpec((1, 0, 0), (2, 0, 0), profile='trapezoidal', peak_speed=10.0,
                    acceleration=1.0)
    T, v, A = spec.timing()
    assert v == pytest.approx(1.0) and T == pytest.approx(2.0)


@pytest.mark.parametrize('kwargs,field', [
    (dict(start=(1, 0, 0), goal=(1, 0, 0), duration=1.0), 'goal'),
    (dict(start=(1, 0, math.nan), goal=(1, 1, 0), duration=1.0), 'start'),
    (dict(start=(1, 0, 0), goal=(1, math.inf, 0), duration=1.0), 'goal'),
    (dict(start=(1, 0, 0), goal=(1, 1, 0), duration=-1.0), 'duration'),
    (dict(start=(1, 0, 0), goal=(1, 1, 0), duration=0.0), 'duration'),
    (dict(start=(1, 0, 0), goal=(1, 1, 0), duration=math.nan), 'duration'),
    (dict(start=(1, 0, 0), goal=(1, 1, 0), duration=1.0, samples=1), 'samples'),
    (dict(start=(1, 0, 0), goal=(1, 1, 0), duration=1.0, samples=10 ** 7), 'samples'),
    (dict(start=(1, 0, 0), goal=(1, 1, 0)), 'duration'),
    (dict(start=(1, 0, 0), goal=(1, 1, 0), duration=1.0, peak_speed=1.0), 'duration'),
    (dict(start=(1, 0, 0), goal=(1, 1, 0), duration=1.0, profile='sine'), 'profile'),
    (dict(start=(1, 0), goal=(1, 1, 0), duration=1.0), 'start'),
    (dict(start=(1, 0, 0), goal=(3, 0, 0), duration=0.5, acceleration=1.0,
          profile='trapezoidal'), 'duration'),
])
def test_bad_path_input_names_the_field(kwargs, field):
    with pytest.raises(InvalidParameterError) as e:
        PathSpec(**kwargs)
    assert e.value.field == field
    assert isinstance(e.value, DimoptError)
    assert field in str(e.value)
