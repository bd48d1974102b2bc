"""The search: the paper's conclusions 1 and 3, agreement of the methods, the global
search against dense grids on the paper's and on varied cases, derivative-free search,
budgets, tasks of several paths, torque limits, and typed errors for bad input."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from dimopt_ros.core.case import Case
from dimopt_ros.core.errors import (DimoptError, InfeasibleError, InvalidParameterError,
                                    PathThroughAxisError, UnreachableError)
from dimopt_ros.core.evaluate import Material, evaluate
from dimopt_ros.core.score import InProcessEvaluator, Request
from dimopt_ros.core.search import (Problem, SearchSettings, descent_gap, optimize, slsqp,
                                    slsqp_together)
from dimopt_ros.core.task import Task, TaskPath
from dimopt_ros.core.trajectory import PathSpec, make_path
from dimopt_ros.study.presets import paper
from dimopt_ros.study.reference import reference_optimum, varied_cases

PLANE_PATHS = [((1.5, 0, 1), (1.5, 1, 1)), ((1.5, 0, 1), (2.5, 0, 1)),
               ((1.5, 0, 1), (0.5, 0, 1)), ((2.0, 0, 1), (2.7, 0.7, 1)),
               ((1.0, 0.5, 1), (0.3, 1.2, 1))]
DEFAULT = PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=101)


def solve(start, goal, gravity=0.0, **search):
    return Case(PathSpec(start, goal, duration=1.0, samples=101), Material(gravity=gravity),
                SearchSettings(**search)).solve()


def dense_grid_best(case: Case, n: int = 70) -> float:
    """The best design of a 70 x 70 grid of (a2, a3) that the search may take (inside the
    reach constraints with the search's clearance)."""
    problem = case.problem()
    a = np.linspace(0.02, 3.0 * problem.d_far, n)
    A2, A3 = np.meshgrid(a, a, indexing='ij')
    X = np.column_stack([A2.ravel(), A3.ravel()])
    allowed = np.array([np.all(problem.constraints(x)[0] >= 0) for x in X])
    vals, _, feasible = problem.evaluate(X[allowed], False, 'dense')
    assert feasible.sum() > 50
    return float(np.min(vals[feasible]))


def polished_reference(case: Case) -> float:
    return reference_optimum(case, levels=60, starts=5)


VARIED = varied_cases(10, 7)
PAPER = [c.case for c in paper()][::24]


# -- the paper's conclusions ---------------------------------------------------------------
@pytest.mark.parametrize('start,goal', PLANE_PATHS)
def test_conclusion_1_links_nearly_stretched_at_the_farthest_point(start, goal):
    r = solve(start, goal)
    stretch = (r.links[1] + r.links[2]) / r.far_distance
    assert 1.0 < stretch < 1.10, stretch


def test_conclusion_1_does_not_depend_on_the_task_time():
    """Without gravity U scales as T^-3, so the optimum is the same for any T."""
    a = Case(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0)).solve()
    b = Case(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=2.0)).solve()
    np.testing.assert_allclose(a.links, b.links, rtol=1e-4)
    assert a.objective / b.objective == pytest.approx(8.0, rel=1e-6)


@pytest.mark.parametrize('start', [(1.5, 0, 1), (2.0, 0, 1), (1.5, 0, 0.5)])
@pytest.mark.parametrize('gravity', [0.0, 9.81])
def test_conclusion_3_radial_motion_costs_less_than_circumferential(start, gravity):
    radial = solve(start, (start[0] - 1.0, 0.0, start[2]), gravity)     # towards z0
    circumferential = solve(start, (start[0], 1.0, start[2]), gravity)
    assert radial.objective < circumferential.objective


# -- methods agree; the global search against dense grids --------------------------------------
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
    assert sq.objective >= best.objective * (1 - 1e-9)


@pytest.mark.parametrize('gravity', [0.0, 9.81])
@pytest.mark.parametrize('start,goal', [((1.5, 0, 1), (1.5, 1, 1)),
                                        ((1.2, 0.2, 0.5), (0.8, 1.0, 1.3)),
                                        ((2.0, -0.5, 1.5), (1.0, 0.8, 0.7))])
def test_global_search_is_never_worse_than_a_dense_grid(start, goal, gravity):
    case = Case(PathSpec(start, goal, duration=1.0, samples=101), Material(gravity=gravity))
    result = case.solve()
    assert result.objective <= dense_grid_best(case) * (1 + 1e-9)
    assert result.converged and result.evaluations <= 60


@pytest.mark.parametrize('case', VARIED + PAPER,
                         ids=[f'varied{i}' for i in range(len(VARIED))]
                         + [f'paper{i}' for i in range(len(PAPER))])
def test_global_search_on_varied_and_paper_cases_beats_a_dense_grid_in_60(case):
    """Cases not tuned for (random start points, heights, directions, lengths, durations,
    profiles, with and without gravity) and a sample of the paper's."""
    result = case.solve()
    assert result.converged and result.evaluations <= 60 and result.rounds <= 20
    assert result.objective <= dense_grid_best(case) * (1 + 1e-9)


@pytest.mark.parametrize('k', [0, 3, 5, 8])
def test_global_search_reaches_the_polished_dense_optimum_to_1e6(k):
    case = (VARIED + PAPER)[k]
    result = case.solve()
    assert result.objective <= polished_reference(case) * (1 + 1e-6)


@pytest.mark.parametrize('k', [0, 4, 10])
def test_without_jacobians_finite_differences_reach_the_same_optimum(k):
    """An evaluator that answers without gradients (another stack's dynamics without
    torque jacobians): the search goes on with finite differences, in <= 150."""
    case = (VARIED + PAPER)[k]
    exact = case.solve()
    withheld = InProcessEvaluator(case.task.sampled(), case.material, gradients=False)
    fd = case.solve(withheld)
    assert fd.gradient == 'finite differences' and exact.gradient == 'exact'
    assert fd.evaluations <= 150 and fd.converged
    assert fd.objective == pytest.approx(exact.objective, rel=1e-6)


@pytest.mark.parametrize('k', [0, 2, 5, 9, 12])
def test_the_descent_gap_is_what_a_local_search_still_gains(k):
    """The optimum check's estimate (one round of 1 + n designs): about nil at the
    search's optimum, of the order of a polish's gain at a design off it; a polish from
    the optimum gains what the gap announced (to 20 %, also on a reach constraint)."""
    case = (VARIED + PAPER)[k]
    result = case.solve()
    x = np.array(result.links[1:])
    value, gap = descent_gap(case.problem(), x)
    assert value == pytest.approx(result.objective, rel=1e-12)
    polished = slsqp(case.problem(), x)[1]
    assert 0 <= gap <= 1e-8 * value and result.objective - polished <= 1e-8 * value
    assert abs(gap - (result.objective - polished)) <= 0.2 * gap + 1e-13 * value
    offs = [x * f for f in ([1.02, 0.99], [1.03, 1.01], [1.02, 1.04], [1.0, 1.1], [1.0, 1.3])
            if np.all(case.problem().constraints(x * f)[0] > 0)]
    off = offs[0]
    problem = case.problem()
    value, gap = descent_gap(problem, off)
    assert problem.evaluations == 3 and problem.rounds == 1
    gain = value - slsqp(case.problem(), off)[1]
    # never much below the gain (inf: the model has no minimum there, a search decides)
    assert gain > 1e-5 * value and gain / 30 <= gap, (gap, gain)
    assert gap <= 30 * gain or gap == math.inf, (gap, gain)


def test_the_descent_gap_sees_a_design_stopped_just_short_of_a_binding_limit():
    """A design 5e-8 (of reach) inside the reach constraint that binds at the optimum, or
    with a1 just above its bound (optimize_a1): the gap is what a local search gains by
    moving onto the limit, above the check's 1e-9, not the nil of the tangent space."""
    case = VARIED[2]
    x = np.array(case.solve().links[1:])
    cons, jac = case.problem().constraints(x)
    i = int(np.argmin(cons))
    assert cons[i] < 1e-9                       # the limit binds at the optimum
    y = x + jac[i] * (5e-8 - cons[i]) / (jac[i] @ jac[i])
    value, gap = descent_gap(case.problem(), y)
    gain = value - slsqp(case.problem(), y)[1]
    assert gain > 1e-8 * value and 0.5 * gain <= gap <= 2 * gain, (gap, gain)
    search = SearchSettings(method='slsqp', optimize_a1=True)
    case3 = Case(VARIED[0].task, VARIED[0].material, search)
    x3 = np.array(case3.solve().links)
    lo = search.a1_bounds[0]
    assert x3[0] - lo < 1e-9                    # a1 at its lower bound
    y3 = x3 + np.array([5e-8, 0.0, 0.0])
    value, gap = descent_gap(case3.problem(), y3)
    gain = value - slsqp(case3.problem(), y3)[1]
    assert gain > 1e-9 * value and 0.5 * gain <= gap <= 2 * gain, (gap, gain)


def test_slsqp_from_the_default_start_ends_feasible_on_the_fold_clearance():
    """From its default start SLSQP runs into the fold limit of the default case; it must
    end on a feasible design there (the former code ended just outside)."""
    r = Case(DEFAULT, search=SearchSettings(method='slsqp')).solve()
    problem = Case(DEFAULT).problem()
    g = problem.constraints(np.array(r.links[1:]))[0]
    assert np.all(g >= -1e-12) and math.isfinite(r.objective) and r.converged


def test_result_carries_history_settings_seed_rounds_and_paths():
    r = solve((1.5, 0, 1), (1.5, 1, 1), seed=7)
    assert r.seed == 7 and r.settings['seed'] == 7 and r.settings['method'] == 'global'
    assert len(r.history) == r.evaluations and 0 < r.rounds < r.evaluations
    assert all(h.objective is None or math.isfinite(h.objective) for h in r.history)
    assert r.ratio == pytest.approx(r.links[2] / r.links[1])
    assert r.gradient_norm >= 0 and r.converged
    assert len(r.paths) == 1 and r.paths[0].objective == pytest.approx(r.objective)
    out = json.loads(json.dumps(r.to_json()))
    for key in ('links', 'ratio', 'objective', 'evaluations', 'rounds', 'converged',
                'far_distance', 'near_distance', 'margin', 'history', 'paths', 'gradient'):
        assert key in out
    assert set(out['paths'][0]) == {'objective', 'weight', 'peak_torque'}
    assert 'torque_margin' not in out


def test_margin_keeps_the_optimum_clear_of_the_stretch():
    r = solve((1.5, 0, 1), (1.5, 1, 1), margin=0.1)
    assert (r.links[1] + r.links[2]) * 0.9 >= r.far_distance * (1 - 1e-9)


def test_a1_can_be_optimised_too():
    r = solve((1.5, 0, 1), (1.5, 1, 1), method='slsqp', optimize_a1=True)
    assert 0.1 <= r.links[0] <= 3.0 and len(r.links) == 3


# -- budget, observer, evaluator protocol -----------------------------------------------------
@pytest.mark.parametrize('budget', [10, 35])
def test_a_budget_stops_the_search_with_the_best_feasible_design(budget):
    counts = []
    case = Case(DEFAULT, search=SearchSettings(max_evaluations=budget))
    problem = case.problem(observer=lambda p: counts.append(p.evaluations))
    r = optimize(problem)
    assert r.evaluations == budget == counts[-1] and not r.converged
    assert 'budget' in r.message
    best = min(h.objective for h in r.history if h.feasible)
    assert r.objective == best
    free = Case(DEFAULT).solve()
    assert r.objective >= free.objective


def test_a_budget_large_enough_changes_nothing():
    free = Case(DEFAULT).solve()
    r = Case(DEFAULT, search=SearchSettings(max_evaluations=500)).solve()
    assert r.converged and r.objective == free.objective and r.evaluations == free.evaluations


def test_each_evaluator_call_is_one_round_and_observed():
    calls, seen = [], []
    inner = InProcessEvaluator([make_path(DEFAULT)])

    def evaluator(links, request):
        assert isinstance(request, Request) and links.shape[1] == 3
        calls.append((links.shape[0], request.gradient))
        return inner(links, request)
    problem = Case(DEFAULT).problem(evaluator, observer=lambda p: seen.append(p.batches))
    r = optimize(problem)
    assert r.rounds == len(calls) == problem.batches == seen[-1] == len(seen)
    assert r.evaluations == sum(n for n, _ in calls) == len(problem.history)
    assert calls[0] == (32, False)        # the coarse grid: one round, values only
    assert problem.best().objective == pytest.approx(r.objective)


def test_an_evaluator_of_the_former_protocol_is_accepted():
    """``(links, request) -> Evaluation`` (one path): reduced to its scores."""
    path = make_path(DEFAULT)
    r = Case(DEFAULT).solve(lambda links, request: evaluate(path, links,
                                                            gradient=request.gradient))
    assert r.objective == Case(DEFAULT).solve().objective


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


# -- tasks of several paths --------------------------------------------------------------------
TASK = Task.from_paths((PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=61),
                        PathSpec((1.5, 1, 1), (1.0, 0.2, 0.6), peak_speed=1.5, samples=61),
                        PathSpec((1.0, 0.2, 0.6), (1.5, 0, 1), duration=1.2, samples=61,
                                 profile='trapezoidal', acceleration=4.0)), (1.0, 2.0, 0.5))


@pytest.mark.parametrize('name', ['effort', 'rms', 'energy', 'peak'])
def test_a_task_objective_is_the_weighted_sum_and_its_gradient_is_exact(name):
    mat = Material(gravity=9.81)
    problem = Problem(TASK, mat, SearchSettings(objective=name))
    x = np.array([1.1, 0.9])
    b = problem.evaluate(x[None, :], True, 'test')
    singles = [Problem(p.spec, mat, SearchSettings(objective=name))
               .evaluate(x[None, :], False, 't').values[0] for p in TASK.paths]
    want = max(singles) if name == 'peak' else float(np.dot(TASK.weights, singles))
    assert b.values[0] == pytest.approx(want, rel=1e-12)
    h = 1e-6
    for j in range(2):
        e = np.eye(2)[j] * h
        up, down = (problem.evaluate((x + s * e)[None, :], False, 'fd').values[0]
                    for s in (1, -1))
        assert b.gradients[0, j] == pytest.approx((up - down) / (2 * h), rel=1e-5, abs=1e-9)


def test_a_task_must_reach_every_path():
    problem = Problem(TASK, Material())
    singles = [Problem(p, Material()) for p in TASK.paths]
    assert problem.d_far == max(s.d_far for s in singles)
    assert problem.d_near == min(s.d_near for s in singles)
    r = optimize(problem)
    assert r.converged and len(r.paths) == 3 and [p.weight for p in r.paths] == [1, 2, 0.5]
    assert r.objective == pytest.approx(sum(p.objective * p.weight for p in r.paths))
    for path in TASK.sampled():
        assert evaluate(path, r.links).feasible[0]


def test_a_task_of_one_path_is_the_path():
    a = Case(DEFAULT).solve()
    b = Case(Task((TaskPath(DEFAULT, 1.0),))).solve()
    c = Case(Task.from_paths((DEFAULT,), (3.0,))).solve()
    assert a.objective == b.objective and a.links == b.links
    assert c.objective == pytest.approx(3 * a.objective, rel=1e-9)
    np.testing.assert_allclose(c.links, a.links, rtol=1e-4)


# -- torque limits ------------------------------------------------------------------------------
def limited_case(fraction: float, joint: int = 1, method: str = 'global',
                 spec: PathSpec = DEFAULT) -> tuple:
    mat = Material(gravity=9.81)
    free = Case(spec, mat, SearchSettings(method=method)).solve()
    peak = np.array(free.paths[0].peak_torque)
    limits = peak * 10.0
    limits[joint] = fraction * peak[joint]
    return free, Case(Task.of(spec, tuple(limits)), mat, SearchSettings(method=method))


@pytest.mark.parametrize('method', ['global', 'slsqp', 'dfp'])
def test_a_torque_limit_below_the_free_optimum_peak_is_met_and_costs_more(method):
    free, case = limited_case(0.97, 1, method)
    r = case.solve()
    limits = np.array(r.torque_limits)
    peak = np.max([p.peak_torque for p in r.paths], axis=0)
    tol = 1e-6 if method != 'dfp' else 1e-4
    assert np.all(peak <= limits * (1 + tol)), (peak, limits)
    assert r.torque_margin[1] == pytest.approx(0.0, abs=tol * limits[1])
    assert r.objective > free.objective
    assert r.converged or method == 'dfp'
    out = r.to_json()
    assert out['torque_margin'] == list(r.torque_margin) and len(out['paths']) == 1


def test_a_joint_without_a_limit_is_unconstrained_and_null_in_json():
    free, case = limited_case(0.97, 1)
    limits = list(case.task.torque_limits)
    limits[0] = limits[2] = math.inf
    r = Case(Task.of(DEFAULT, tuple(limits)), case.material).solve()
    out = json.loads(json.dumps(r.to_json()))
    assert out['torque_limits'][0] is None and out['torque_margin'][2] is None
    assert out['torque_margin'][1] == pytest.approx(0.0, abs=1e-6 * limits[1])
    assert out['paths'][0]['torque_margin'][1] == out['torque_margin'][1]
    assert r.objective > free.objective


def test_objective_at_is_the_task_objective_and_is_not_counted():
    problem = Problem(TASK, Material(gravity=9.81))
    links = np.array([1.0, 1.1, 0.9])
    want = problem.evaluate(links[None, 1:], False, 'x').values[0]
    n = problem.evaluations
    assert problem.objective_at(links) == want and problem.evaluations == n
    assert problem.objective_at([1.0, 0.2, 0.2]) == math.inf


def test_limits_no_design_can_meet_say_which_joint_and_by_how_much():
    _free, case = limited_case(0.2, 1)
    with pytest.raises(InfeasibleError) as e:
        case.solve()
    msg = str(e.value)
    assert 'joint 2' in msg and 'over its limit' in msg and 'N m' in msg


def test_limits_of_a_three_path_task_with_a_payload():
    mat = Material(gravity=9.81, payload_mass=0.5)
    free = Case(TASK, mat).solve()
    peak = np.max([p.peak_torque for p in free.paths], axis=0)
    limits = tuple(peak * np.array([1.5, 0.95, 1.5]))
    r = Case(Task(TASK.paths, torque_limits=limits), mat).solve()
    assert np.all(np.array(r.torque_margin) >= -1e-6 * np.array(limits))
    assert r.objective > free.objective and r.converged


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
                                          (dict(margin=0.5), 'margin'),
                                          (dict(margin=math.nan), 'margin'),
                                          (dict(method='newton'), 'method'),
                                          (dict(a1=-1.0), 'a1'),
                                          (dict(objective='cost'), 'objective'),
                                          (dict(seed=-1), 'seed'),
                                          (dict(seed=2 ** 63), 'seed'),
                                          (dict(seed=1.5), 'seed'),
                                          (dict(seed='7'), 'seed'),
                                          (dict(max_evaluations=-1), 'max_evaluations'),
                                          (dict(max_evaluations=2.0), 'max_evaluations'),
                                          (dict(memory_mb=0.0), 'memory_mb'),
                                          (dict(optimize_a1='yes'), 'optimize_a1'),
                                          (dict(initial=(1.0,)), 'initial'),
                                          (dict(initial=(1.0, -1.0)), 'initial[1]'),
                                          (dict(a1_bounds=(2.0, 1.0)), 'a1_bounds'),
                                          (dict(tolerance=0.0), 'tolerance')])
def test_bad_search_settings_name_the_field(kwargs, field):
    with pytest.raises(InvalidParameterError) as e:
        SearchSettings(**kwargs)
    assert e.value.field == field


def test_the_seed_is_accepted_across_its_range():
    assert SearchSettings(seed=0).seed == 0
    assert SearchSettings(seed=2 ** 63 - 1).seed == 2 ** 63 - 1


def test_a_path_close_to_joint_2_has_no_feasible_design_with_a_margin():
    with pytest.raises(InfeasibleError) as e:
        solve((0.2, 0, 1), (0.2, 2.0, 1), margin=0.1)
    assert 'too close to joint 2' in str(e.value)


def test_the_global_search_does_not_optimise_a1():
    with pytest.raises(InvalidParameterError) as e:
        solve((1.5, 0, 1), (1.5, 1, 1), optimize_a1=True)
    assert e.value.field == 'optimize_a1'


def test_a_wrong_evaluator_answer_is_a_dimopt_error():
    with pytest.raises(DimoptError):
        Case(DEFAULT).solve(lambda links, request: [])
