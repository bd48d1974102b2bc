"""The search: the paper's conclusions 1 and 3, agreement of the methods, the global
stage against a dense grid, and typed errors for bad input."""
from __future__ import annotations

import math

import numpy as np
import pytest

from dimopt_ros.core.case import Case
from dimopt_ros.core.errors import (InfeasibleError, InvalidParameterError,
                                    PathThroughAxisError, UnreachableError)
from dimopt_ros.core.evaluate import Material, evaluate
from dimopt_ros.core.search import Problem, SearchSettings, optimize
from dimopt_ros.core.trajectory import PathSpec, make_path

PLANE_PATHS = [((1.5, 0, 1), (1.5, 1, 1)), ((1.5, 0, 1), (2.5, 0, 1)),
               ((1.5, 0, 1), (0.5, 0, 1)), ((2.0, 0, 1), (2.7, 0.7, 1)),
               ((1.0, 0.5, 1), (0.3, 1.2, 1))]


def solve(start, goal, gravity=0.0, **search):
    return Case(PathSpec(start, goal, duration=1.0, samples=101), Material(gravity=gravity),
                SearchSettings(**search)).solve()


@pytest.mark.parametrize('start,goal', PLANE_PATHS)
def test_conclusion_1_links_nearly_stretched_at_the_farthest_point(start, goal):
    r = solve(start, goal)
    stretch = (r.links[1] + r.links[2]) / r.far_distance
    assert 1.0 < stretch < 1.10, stretch


def test_conclusion_1_does_not_depend_on_the_task_time():
    """Without gravity U scales as T^-3, so the optimum is the same for any T."""
    a = Case(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0)).solve()
    b = Case(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=2.0)).solve()
    np.testing.assert_allclose(a.links, b.links, rtol=1e-5)
    assert a.objective / b.objective == pytest.approx(8.0, rel=1e-6)


@pytest.mark.parametrize('start', [(1.5, 0, 1), (2.0, 0, 1), (1.5, 0, 0.5)])
@pytest.mark.parametrize('gravity', [0.0, 9.81])
def test_conclusion_3_radial_motion_costs_less_than_circumferential(start, gravity):
    radial = solve(start, (start[0] - 1.0, 0.0, start[2]), gravity)     # towards z0
    circumferential = solve(start, (start[0], 1.0, start[2]), gravity)
    assert radial.objective < circumferential.objective


@pytest.mark.parametrize('gravity', [0.0, 9.81])
@pytest.mark.parametrize('start,goal', PLANE_PATHS[:3])
def test_dfp_and_slsqp_reach_the_same_local_optimum(start, goal, gravity):
    best = solve(start, goal, gravity)
    x0 = (best.links[1] * 1.04, best.links[2] * 0.97)
    dfp = solve(start, goal, gravity, method='dfp', initial=x0)
    sq = solve(start, goal, gravity, method='slsqp', initial=x0)
    np.testing.assert_allclose(dfp.links, sq.links, rtol=1e-4)
    assert dfp.converged and sq.converged
    assert dfp.objective == pytest.approx(sq.objective, rel=1e-6)


def dense_grid_best(case: Case, n: int = 70) -> float:
    problem = case.problem()
    lo = abs(problem.d_near) * 0 + 0.02
    hi = 3.0 * problem.d_far
    a = np.linspace(lo, hi, n)
    A2, A3 = np.meshgrid(a, a, indexing='ij')
    links = np.column_stack([np.full(A2.size, case.search.a1), A2.ravel(), A3.ravel()])
    vals, _, feasible = problem.evaluate(links[:, 1:], False, 'dense')
    assert feasible.sum() > 50
    return float(np.min(vals[feasible]))


@pytest.mark.parametrize('gravity', [0.0, 9.81])
@pytest.mark.parametrize('start,goal', [((1.5, 0, 1), (1.5, 1, 1)),
                                        ((1.2, 0.2, 0.5), (0.8, 1.0, 1.3)),
                                        ((2.0, -0.5, 1.5), (1.0, 0.8, 0.7))])
def test_global_search_is_never_worse_than_a_dense_grid(start, goal, gravity):
    case = Case(PathSpec(start, goal, duration=1.0, samples=101), Material(gravity=gravity))
    result = case.solve()
    assert result.objective <= dense_grid_best(case) * (1 + 1e-9)


def test_result_carries_history_settings_and_seed():
    r = solve((1.5, 0, 1), (1.5, 1, 1), seed=7)
    assert r.seed == 7 and r.settings['seed'] == 7 and r.settings['method'] == 'global'
    assert len(r.history) >= r.evaluations - 1 > 100
    assert all(h.objective is None or math.isfinite(h.objective) for h in r.history)
    assert r.ratio == pytest.approx(r.links[2] / r.links[1])
    assert r.gradient_norm >= 0 and r.converged


def test_margin_keeps_the_optimum_clear_of_the_stretch():
    r = solve((1.5, 0, 1), (1.5, 1, 1), margin=0.1)
    assert (r.links[1] + r.links[2]) * 0.9 >= r.far_distance * (1 - 1e-9)


def test_a1_can_be_optimised_too():
    r = solve((1.5, 0, 1), (1.5, 1, 1), method='slsqp', optimize_a1=True)
    assert 0.1 <= r.links[0] <= 3.0 and len(r.links) == 3


# -- bad input ---------------------------------------------------------------------------
@pytest.mark.parametrize('links,field', [([1.0, -0.5, 1.0], 'a2'), ([0.0, 1.0, 1.0], 'a1'),
                                         ([1.0, 1.0, math.nan], 'a3'),
                                         ([1.0, math.inf, 1.0], 'a2')])
def test_bad_links_name_the_field(links, field):
    path = make_path(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0))
    with pytest.raises(InvalidParameterError) as e:
        evaluate(path, links)
    assert e.value.field == field


def test_unreachable_path_names_the_sample():
    path = make_path(PathSpec((1.5, 0, 1), (3.5, 0, 1), duration=1.0, samples=11))
    with pytest.raises(UnreachableError) as e:
        evaluate(path, [1.0, 1.0, 1.0], strict=True)
    # s(t) = 4 t^2 for t < 0.5: sample 4 (t = 0.4) is the first beyond a2 + a3 = 2
    assert e.value.kind == 'out of reach' and e.value.index == 4
    assert 'sample 4' in str(e.value) and 't=0.4' in str(e.value)


def test_path_through_the_z_axis_is_refused():
    path = make_path(PathSpec((-1, 0, 1), (1, 0, 1), duration=1.0, samples=11))
    with pytest.raises(PathThroughAxisError) as e:
        evaluate(path, [1.0, 1.0, 1.0])
    assert e.value.index == 5


def test_infeasible_design_is_flagged_not_nan():
    path = make_path(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0))
    ev = evaluate(path, [[1.0, 0.5, 0.5], [1.0, 1.0, 1.0]])
    assert list(ev.feasible) == [False, True]
    assert 'out of reach' in ev.reasons[0]
    assert np.all(np.isfinite(ev.tau))


@pytest.mark.parametrize('kwargs,field', [(dict(margin=0.7), 'margin'),
                                          (dict(margin=math.nan), 'margin'),
                                          (dict(method='newton'), 'method'),
                                          (dict(a1=-1.0), 'a1'),
                                          (dict(objective='cost'), 'objective')])
def test_bad_search_settings_name_the_field(kwargs, field):
    with pytest.raises(InvalidParameterError) as e:
        SearchSettings(**kwargs)
    assert e.value.field == field


def test_a_path_close_to_joint_2_has_no_feasible_design_with_a_margin():
    with pytest.raises(InfeasibleError) as e:
        solve((0.2, 0, 1), (0.2, 2.0, 1), margin=0.1)
    assert 'too close to joint 2' in str(e.value)


def test_problem_counts_evaluations():
    p = Problem(make_path(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0)), Material(),
                SearchSettings(method='slsqp'))
    r = optimize(p)
    assert r.evaluations == p.evaluations == len(p.history)


@pytest.mark.parametrize('gravity', [0.0, 9.81])
def test_searches_run_together_in_batches_and_see_what_they_see_alone(gravity):
    """SLSQP from several starts at once (the global stage's multi-start): every round of
    their evaluations is one batch, and each search ends where it ends when run alone
    from the same start with the same objective scale."""
    from dimopt_ros.core.search import slsqp, slsqp_together
    path = make_path(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=40))
    counts = [0]                # evaluations after every batch (the observer's call)
    together = Problem(path, Material(gravity=gravity), SearchSettings(),
                       observer=lambda p: counts.append(p.evaluations))
    starts = together.from_unit(np.array([0.1, 0.5, 0.9, 0.3]),
                                np.array([0.0, 0.5, -0.5, 0.9]))
    results = slsqp_together(together, starts)
    sizes = np.diff(counts)
    assert sizes[0] == 4 and max(sizes[1:]) > 1          # batches, not one design each
    for start, (x, f, ok, _msg) in zip(starts, results):
        alone = Problem(path, Material(gravity=gravity), SearchSettings())
        alone.set_scale(together.scale(starts[0]))
        xa, fa, oka, _ = slsqp(alone, start)
        np.testing.assert_array_equal(x, xa)
        assert f == fa and ok == oka
