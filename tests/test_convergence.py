"""Convergence of the objective with the number of instants N (issue 18, section 1).

The profiles' accelerations jump at their knots; the path carries each knot twice (the
left and the right acceleration), so the trapezoidal rule integrates each smooth phase
on its own and U converges as dt^2. Without the knot rows (the scheme before: one value
at a knot, the rule running across the jump) it converges as dt only; the tests below
show both, so that the order test can fail.
"""
from __future__ import annotations

import functools

import numpy as np
import pytest

from dimopt_ros.core.evaluate import Material, evaluate
from dimopt_ros.core.objective import OBJECTIVES, objective
from dimopt_ros.core.trajectory import PathSpec, make_path, path_from_arrays

LINKS = {'default': [1.0, 1.0, 0.9], 'radial': [1.0, 1.5, 1.3]}
CASES = {   # (path, links): the default case of the README, both profiles, and a radial move
    'triangular': (dict(start=(1.5, 0, 1), goal=(1.5, 1, 1), duration=1.0), 'default'),
    # accelerate for 0.2 T, cruise 0.6 T: N - 1 = 50, 100, 200 split exactly 1 : 3 : 1
    'trapezoidal': (dict(start=(1.5, 0, 1), goal=(1.5, 1, 1), peak_speed=1.25,
                         acceleration=6.25, profile='trapezoidal'), 'default'),
    'radial': (dict(start=(1.5, 0, 0.5), goal=(2.5, 0, 0.5), duration=1.0), 'radial'),
}
REFERENCE = 100_000


def path_of(case: str, samples: int):
    return make_path(PathSpec(samples=samples, **CASES[case][0]))


def without_knot_rows(path):
    """The path with one row per instant: each knot keeps only its right-hand row (the
    acceleration of the phase after it), as the sampling before the knot rows did."""
    keep = np.ones(path.samples, dtype=bool)
    keep[path.knots] = False
    return path_from_arrays(path.times[keep], path.positions[keep], path.velocities[keep],
                            path.accelerations[keep])


def value(path, case: str, gravity: float, name: str = 'effort') -> float:
    ev = evaluate(path, LINKS[CASES[case][1]], Material(gravity=gravity))
    assert ev.feasible.all()
    return float(objective(name, ev.times, ev.tau, ev.qd)[0][0])


@functools.lru_cache(maxsize=None)
def reference(case: str, gravity: float) -> float:
    return value(path_of(case, REFERENCE), case, gravity)


@pytest.mark.parametrize('gravity', [0.0, 9.81])
@pytest.mark.parametrize('case', ['triangular', 'trapezoidal'])
def test_effort_at_101_instants_is_within_1e4_of_the_converged_value(case, gravity):
    path = path_of(case, 101)
    assert path.instants == 101 and path.samples == 101 + len(path.spec.knots())
    assert value(path, case, gravity) == pytest.approx(reference(case, gravity), rel=1e-4)
    # the sampling without knot rows fails this: it is off by 5e-4 to 3e-3
    old = value(without_knot_rows(path), case, gravity)
    assert abs(old / reference(case, gravity) - 1.0) > 5e-4


@pytest.mark.parametrize('case', ['triangular', 'trapezoidal'])
def test_every_objective_at_101_instants_is_converged(case):
    """peak, rms and energy use both sides of a knot too: within 3e-4 of N = 100 000
    (the peak exactly: here it lies at the goal, an instant of every grid)."""
    fine, coarse = path_of(case, REFERENCE), path_of(case, 101)
    for name in OBJECTIVES:
        ref, got = (value(p, case, 9.81, name) for p in (fine, coarse))
        assert got == pytest.approx(ref, rel=1e-12 if name == 'peak' else 3e-4)


@pytest.mark.parametrize('gravity', [0.0, 9.81])
@pytest.mark.parametrize('case', ['triangular', 'trapezoidal', 'radial'])
def test_error_falls_as_dt_squared(case, gravity):
    """Halving dt (N = 51, 101, 201) divides the error by 4 with the knot rows, by 2
    without them."""
    ref = reference(case, gravity)
    paths = [path_of(case, n) for n in (51, 101, 201)]
    err = [value(p, case, gravity) - ref for p in paths]
    old = [value(without_knot_rows(p), case, gravity) - ref for p in paths]
    for e0, e1 in zip(err, err[1:]):
        assert 3.7 < e0 / e1 < 4.3
    for e0, e1 in zip(old, old[1:]):
        assert 1.7 < e0 / e1 < 2.3
    assert abs(old[1]) > 10 * abs(err[1])


@pytest.mark.parametrize('case', ['triangular', 'trapezoidal'])
def test_gradient_with_knots_equals_central_differences(case):
    links = np.array(LINKS[CASES[case][1]])
    path = path_of(case, 101)
    mat = Material(gravity=9.81)
    ev = evaluate(path, links, mat, gradient=True)
    _, grad = objective('effort', ev.times, ev.tau, ev.qd, ev.dtau, ev.dqd)
    h = 1e-6
    fd = []
    for j in range(3):
        step = np.eye(3)[j] * h
        up, down = (evaluate(path, links + s, mat) for s in (step, -step))
        fd.append((objective('effort', up.times, up.tau, up.qd)[0][0]
                   - objective('effort', down.times, down.tau, down.qd)[0][0]) / (2 * h))
    np.testing.assert_allclose(grad[0], fd, rtol=1e-7)


def test_peak_torque_at_the_knot_is_found_exactly():
    """On the radial move the largest torque (joint 2) comes at T/2 on the accelerating
    side. With the knot rows N = 101 finds it to rounding: it is the limit from the left
    of a 100 000-instant sampling that stays inside the phases; without them the
    accelerating value at T/2 is never evaluated and the peak is missed by about 5 %."""
    path = path_of('radial', 101)
    ev = evaluate(path, LINKS['radial'], Material())
    peak = objective('peak', ev.times, ev.tau, ev.qd)[0][0]
    row, joint = np.unravel_index(np.argmax(np.abs(ev.tau[0])), ev.tau[0].shape)
    assert ev.times[row] == 0.5 and row in path.knots and joint == 1   # left row, joint 2
    fine = path_of('radial', REFERENCE - 1)
    inside = np.ones(fine.samples, dtype=bool)
    inside[fine.knots] = inside[fine.knots + 1] = False                # not at T/2 itself
    fine_ev = evaluate(fine, LINKS['radial'], Material())
    limit = np.abs(fine_ev.tau[0][inside]).max()
    assert peak == pytest.approx(limit, rel=1e-4)
    old = without_knot_rows(path)
    old_ev = evaluate(old, LINKS['radial'], Material())
    assert objective('peak', old_ev.times, old_ev.tau, old_ev.qd)[0][0] < 0.97 * peak
