"""Scores and the memory-bounded scorer: chunks of designs and rows add up to the whole
evaluation (knots at chunk boundaries included); the working memory stays under the
bound; the evaluator protocol."""
from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from dimopt_ros.core.errors import InvalidParameterError
from dimopt_ros.core.evaluate import Material, evaluate
from dimopt_ros.core.objective import OBJECTIVES, objective
from dimopt_ros.core.score import (BYTES_GRADIENT, InProcessEvaluator, Request, chunk_plan,
                                   evaluate_rows, score_path, scores_from_evaluation)
from dimopt_ros.core.trajectory import PathSpec, make_path

TRAPEZOID = PathSpec((1.5, 0, 1), (1.2, 1.0, 1.3), duration=1.0, acceleration=6.0,
                     profile='trapezoidal', samples=301)
LINKS = np.array([[1.0, 1.0, 1.0], [1.0, 0.9, 1.2], [1.0, 0.5, 0.5],   # the last: too short
                  [1.0, 1.3, 0.8], [1.0, 1.1, 1.05]])


@pytest.mark.parametrize('name', OBJECTIVES)
def test_scores_of_an_evaluation_are_its_objective_and_peaks(name):
    path = make_path(TRAPEZOID)
    ev = evaluate(path, LINKS, Material(gravity=9.81), gradient=True)
    s = scores_from_evaluation(ev, name, gradient=True, jacobians=True)
    vals, grads = objective(name, ev.times, ev.tau, ev.qd, ev.dtau, ev.dqd)
    ok = ev.feasible
    assert list(s.feasible) == list(ok) and not ok[2] and s.reasons[2]
    np.testing.assert_array_equal(s.value[ok], vals[ok])
    np.testing.assert_array_equal(s.gradient[ok], grads[ok])
    np.testing.assert_array_equal(s.peak[ok], np.max(np.abs(ev.tau[ok]), axis=1))
    assert np.isinf(s.value[2]) and np.all(np.isinf(s.peak[2]))
    assert s.tau is ev.tau and s.dtau is ev.dtau


def test_scores_without_the_jacobians_have_no_gradient():
    ev = evaluate(make_path(TRAPEZOID), LINKS, Material())
    s = scores_from_evaluation(ev, 'effort', gradient=True)
    assert s.gradient is None and s.tau is None and s.dtau is None


@pytest.mark.parametrize('name', OBJECTIVES)
@pytest.mark.parametrize('gravity', [0.0, 9.81])
def test_chunked_scores_equal_the_whole_evaluation(name, gravity):
    """A tiny memory bound splits the designs and rows into many chunks: the integrals
    add up over the chunks (their boundary rows shared, knots included), the peaks and
    the per-row torques are the same."""
    path = make_path(TRAPEZOID)
    assert path.samples > TRAPEZOID.samples          # the knots are rows of their own
    mat = Material(gravity=gravity)
    whole = score_path(path, LINKS, mat, name, gradient=True, jacobians=True)
    assert whole.chunks == 1
    mem = 20 * BYTES_GRADIENT                        # 20 (design, row) pairs per call
    parts = score_path(path, LINKS, mat, name, gradient=True, jacobians=True,
                       memory=mem)
    assert parts.chunks >= LINKS.shape[0] * (path.samples // 20)
    ok = whole.feasible
    assert list(parts.feasible) == list(ok)
    np.testing.assert_allclose(parts.value[ok], whole.value[ok], rtol=1e-12)
    np.testing.assert_allclose(parts.gradient[ok], whole.gradient[ok], rtol=1e-11,
                               atol=1e-12 * np.max(np.abs(whole.gradient[ok])))
    np.testing.assert_array_equal(parts.peak, whole.peak)
    np.testing.assert_array_equal(parts.tau, whole.tau)
    np.testing.assert_array_equal(parts.dtau, whole.dtau)


def test_chunk_boundaries_on_every_row_of_a_knot():
    """Chunks of 2 and 3 rows: boundaries fall on both rows of every knot."""
    spec = PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=9)
    path = make_path(spec)
    knots = np.flatnonzero(np.diff(path.times) == 0)
    assert knots.size == 1
    whole = score_path(path, LINKS[:2], Material(gravity=9.81), 'effort', gradient=True)
    for rows in (2, 3):
        mem = rows * BYTES_GRADIENT
        parts = score_path(path, LINKS[:2], Material(gravity=9.81), 'effort', gradient=True,
                           memory=mem)
        assert parts.chunks == 2 * (path.samples - 1 + rows - 2) // (rows - 1)
        np.testing.assert_allclose(parts.value, whole.value, rtol=1e-13)
        np.testing.assert_allclose(parts.gradient, whole.gradient, rtol=1e-12)


def test_the_reason_of_an_infeasible_design_names_its_row_in_the_whole_path():
    path = make_path(PathSpec((1.5, 0, 1), (3.0, 0, 1), duration=1.0, samples=101))
    links = np.array([[1.0, 1.0, 1.0]])
    whole = score_path(path, links)
    parts = score_path(path, links, memory=10 * 450)
    assert not whole.feasible[0] and whole.reasons == parts.reasons


def test_the_working_memory_stays_under_the_bound():
    """20 000 rows, 6 designs, with the gradient: 200 MB in one call; in chunks under an
    8 MB bound the traced peak stays under it (plus the outputs)."""
    path = make_path(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=20_000))
    links = np.tile([1.0, 1.1, 1.0], (6, 1))
    score_path(path, links[:1], gradient=True, memory=8e6)   # warm the caches
    tracemalloc.start()
    s = score_path(path, links, gradient=True, memory=8e6)
    _cur, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert s.chunks >= 6 * 20_000 * BYTES_GRADIENT / 8e6
    assert peak < 8e6 * 1.5, peak / 1e6


def test_the_chunk_plan_respects_the_bound():
    for designs, rows in ((1, 100_002), (40, 100_002), (200, 101), (3, 5)):
        for gradient in (False, True):
            dc, rc = chunk_plan(designs, rows, gradient, 64e6)
            per = BYTES_GRADIENT if gradient else 450
            assert dc * rc * per <= 64e6 or (dc, rc) == (designs, rows)
            assert 1 <= dc <= designs and 2 <= rc <= rows


@pytest.mark.parametrize('jacobians', [False, True])
def test_evaluate_rows_assembles_the_whole_evaluation_from_chunks(jacobians):
    """What a dynamics node answers with: every row of q, qd, qdd, tau (the jacobians
    only when asked), in chunks under the bound, equal to one call."""
    path = make_path(TRAPEZOID)
    mat = Material(gravity=9.81)
    whole = evaluate(path, LINKS, mat, gradient=True)
    ev, scores = evaluate_rows(path, LINKS, mat, 'effort', True, jacobians,
                               memory=30 * BYTES_GRADIENT)
    assert scores.chunks > 10 and list(ev.feasible) == list(whole.feasible)
    for key in ('q', 'qd', 'qdd', 'tau'):
        np.testing.assert_array_equal(getattr(ev, key), getattr(whole, key))
    if jacobians:
        np.testing.assert_array_equal(ev.dtau, whole.dtau)
        np.testing.assert_array_equal(ev.dqd, whole.dqd)
    else:
        assert ev.dtau is None and ev.dqd is None and scores.tau is None
    ref = scores_from_evaluation(whole, 'effort', True)
    ok = whole.feasible
    np.testing.assert_allclose(scores.value[ok], ref.value[ok], rtol=1e-12)
    np.testing.assert_allclose(scores.gradient[ok], ref.gradient[ok], rtol=1e-11)
    one, s1 = evaluate_rows(path, LINKS, mat, 'effort', True, jacobians)
    assert s1.chunks == 1 and (one.dtau is not None) == jacobians


def test_the_in_process_evaluator_answers_one_score_per_path():
    paths = [make_path(TRAPEZOID), make_path(PathSpec((1.5, 0, 1), (1.5, 1, 1),
                                                      duration=1.0))]
    ev = InProcessEvaluator(paths, Material())
    out = ev(LINKS, Request(gradient=True, jacobians=True, objective='rms'))
    assert len(out) == 2 and all(s.gradient is not None and s.tau is not None for s in out)
    assert out[1].tau.shape == (5, paths[1].samples, 3)
    blind = InProcessEvaluator(paths, Material(), gradients=False)
    out = blind(LINKS, Request(gradient=True))
    assert all(s.gradient is None for s in out)


def test_bad_requests_and_bounds_are_invalid_parameters():
    with pytest.raises(InvalidParameterError) as e:
        Request(objective='cost')
    assert e.value.field == 'objective'
    with pytest.raises(InvalidParameterError) as e:
        score_path(make_path(TRAPEZOID), LINKS, memory=0.0)
    assert e.value.field == 'memory'
