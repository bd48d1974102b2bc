"""Speed profiles and path validation."""
from __future__ import annotations

import math

import numpy as np
import pytest

from dimopt_ros.core.errors import DimoptError, InvalidParameterError
from dimopt_ros.core.objective import trapezoid_weights
from dimopt_ros.core.trajectory import MAX_ROWS, PathSpec, make_path, path_from_arrays, \
    split_intervals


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


# -- knots: the instants where the profile's acceleration jumps ------------------------

def test_triangular_path_carries_its_knot_twice():
    spec = PathSpec((1, 0, 1), (1, 2, 1), duration=2.0, samples=11)
    path = make_path(spec)
    assert spec.knots() == (1.0,)
    assert path.samples == 12 and path.instants == 11      # N instants, N + K rows
    assert list(path.knots) == [5]
    k = 5
    assert path.times[k] == path.times[k + 1] == 1.0
    np.testing.assert_array_equal(path.positions[k], path.positions[k + 1])
    np.testing.assert_array_equal(path.velocities[k], path.velocities[k + 1])
    assert path.accelerations[k, 1] == pytest.approx(2.0)     # left: accelerating
    assert path.accelerations[k + 1, 1] == pytest.approx(-2.0)   # right: decelerating
    np.testing.assert_allclose(np.diff(np.unique(path.times)), 0.2, rtol=1e-12)
    assert np.all(np.diff(path.times) >= 0.0)


def test_trapezoidal_grid_holds_both_knots_and_shares_the_intervals():
    # accelerate 0.5 s, cruise 1.5 s, decelerate 0.5 s: 10 intervals -> 2 + 6 + 2
    spec = PathSpec((1, 0, 0), (3, 0, 0), profile='trapezoidal', peak_speed=1.0,
                    acceleration=2.0, samples=11)
    assert spec.knots() == pytest.approx((0.5, 2.0))
    path = make_path(spec)
    assert path.samples == 13 and path.instants == 11
    np.testing.assert_allclose(path.times, [0, .25, .5, .5, .75, 1, 1.25, 1.5, 1.75, 2, 2,
                                            2.25, 2.5], atol=1e-15)
    speed = path.velocities[:, 0]
    acc = path.accelerations[:, 0]
    for k, (left, right) in zip(path.knots, ((2.0, 0.0), (0.0, -2.0))):
        assert speed[k] == speed[k + 1] == pytest.approx(1.0)
        assert (acc[k], acc[k + 1]) == pytest.approx((left, right))
    # positions follow the exact profile at every row
    t = path.times
    s = np.where(t <= 0.5, t * t, np.where(t <= 2.0, t - 0.25, 2.0 - (2.5 - t) ** 2))
    np.testing.assert_allclose(path.positions[:, 0], 1.0 + s, atol=1e-14)
    # 12 instants: the 11 intervals share out as 2.2 / 6.6 / 2.2 -> 2 + 7 + 2
    share = np.diff(np.unique(make_path(PathSpec(
        (1, 0, 0), (3, 0, 0), profile='trapezoidal', peak_speed=1.0, acceleration=2.0,
        samples=12)).times))
    np.testing.assert_allclose(share, [0.25] * 2 + [1.5 / 7] * 7 + [0.25] * 2)


def test_integrals_of_the_profile_are_exact_with_knots():
    """The speed is linear and the acceleration constant within each phase, so the
    trapezoidal rule over the rows (each phase on its own) integrates them exactly at any
    N: the path length and the zero net change of speed."""
    for spec in (PathSpec((1, 0, 0), (1, 3, 0), duration=2.0, samples=8),
                 PathSpec((1, 0, 0), (3, 1, 0), profile='trapezoidal', peak_speed=1.3,
                          acceleration=2.2, samples=9)):
        path = make_path(spec)
        w = trapezoid_weights(path.times)
        speed = np.linalg.norm(path.velocities, axis=1)
        assert np.sum(w * speed) == pytest.approx(spec.length, rel=1e-13)
        assert np.sum(w[:, None] * path.accelerations) == pytest.approx(0.0, abs=1e-12)
        # the weights are the sum of each phase's own trapezoidal weights
        edges = np.concatenate([[0], path.knots + 1, [path.samples]])
        own = np.zeros_like(w)
        for lo, hi in zip(edges[:-1], edges[1:]):
            own[lo:hi] += trapezoid_weights(path.times[lo:hi])
        np.testing.assert_allclose(w, own, rtol=0, atol=1e-15)


def test_trapezoid_that_cannot_cruise_has_one_knot():
    spec = PathSpec((1, 0, 0), (2, 0, 0), profile='trapezoidal', peak_speed=10.0,
                    acceleration=1.0, samples=3)
    assert spec.knots() == pytest.approx((1.0,))
    path = make_path(spec)
    assert path.samples == 4 and list(path.knots) == [1]
    by_duration = PathSpec((1, 0, 0), (2, 0, 0), profile='trapezoidal', duration=2.0,
                           acceleration=1.0, samples=3)
    assert len(by_duration.phases()) == 2


@pytest.mark.parametrize('kwargs,least', [
    (dict(duration=1.0), 3),
    (dict(profile='trapezoidal', peak_speed=0.5, acceleration=2.0), 4),
])
def test_samples_must_cover_every_phase(kwargs, least):
    with pytest.raises(InvalidParameterError) as e:
        PathSpec((1, 0, 0), (2, 0, 0), samples=least - 1, **kwargs)
    assert e.value.field == 'samples' and f'>= {least}' in str(e.value)
    PathSpec((1, 0, 0), (2, 0, 0), samples=least, **kwargs)


def test_split_intervals_largest_remainder():
    assert split_intervals(10, [0.5, 1.5, 0.5]) == [2, 6, 2]
    assert split_intervals(11, [0.5, 1.5, 0.5]) == [2, 7, 2]
    assert split_intervals(99, [1.0, 1.0]) == [50, 49]
    assert split_intervals(3, [1e-6, 1.0, 1e-6]) == [1, 1, 1]   # each phase at least 1
    assert split_intervals(5, [1e-6, 1.0, 1e-6]) == [1, 3, 1]
    assert sum(split_intervals(1000, [0.1, 0.7, 0.2])) == 1000


def test_path_from_arrays_accepts_knots():
    path = make_path(PathSpec((1, 0, 0), (3, 1, 0), profile='trapezoidal', peak_speed=1.3,
                              acceleration=2.2, samples=21))
    again = path_from_arrays(path.times + 5.0, path.positions.ravel(),
                             path.velocities, path.accelerations)
    np.testing.assert_allclose(again.times, path.times, atol=1e-12)
    np.testing.assert_array_equal(again.knots, path.knots)
    assert again.instants == 21


def _rows(n=6):
    t = np.linspace(0.0, 1.0, n)
    p = np.column_stack([1.0 + t, t, 0 * t])
    return t, p, np.ones_like(p), np.zeros_like(p)


@pytest.mark.parametrize('change,field', [
    (lambda t, p, v, a: (t[::-1], p, v, a), 'times'),                      # decreasing
    (lambda t, p, v, a: (np.r_[t[:3], t[2], t[2], t[4:]], np.r_[p[:3], p[2:3], p[2:3],
                         p[4:]], np.r_[v[:5], v[4:]], np.r_[a[:5], a[4:]]), 'times'),  # x3
    (lambda t, p, v, a: (np.r_[t[0], t[:-1]], p, v, a), 'times'),          # first repeated
    (lambda t, p, v, a: (np.r_[t[1:], t[-1]], p, v, a), 'times'),          # last repeated
    (lambda t, p, v, a: (np.r_[t[:2], t[1], t[3:]], p, v, a), 'positions'),  # knot differs
    (lambda t, p, v, a: (np.r_[t[:1], np.nan, t[2:]], p, v, a), 'times'),
    (lambda t, p, v, a: (t, np.where(p == p[1, 1], np.nan, p), v, a), 'positions'),
    (lambda t, p, v, a: (t, p, v[:-1], a), 'velocities'),
    (lambda t, p, v, a: (t[:1], p[:1], v[:1], a[:1]), 'times'),
])
def test_path_from_arrays_refuses_bad_rows(change, field):
    with pytest.raises(InvalidParameterError) as e:
        path_from_arrays(*change(*_rows()))
    assert e.value.field == field


def test_path_from_arrays_refuses_too_many_rows():
    n = MAX_ROWS + 1
    t = np.arange(n, dtype=float)
    with pytest.raises(InvalidParameterError) as e:
        path_from_arrays(t, np.ones((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)))
    assert e.value.field == 'times'
