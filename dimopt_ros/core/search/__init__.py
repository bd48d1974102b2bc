"""The search over link lengths: the default global search, SLSQP with the exact gradient,
and DFP with a mixed penalty (the paper).

Variables are (a2, a3) with a1 fixed, or (a1, a2, a3) with ``optimize_a1`` (slsqp, dfp).
The reach constraints over every path of the task, with margin m (the fraction of reach
kept clear of the singularities), are
    g_far  = (1 - m_far)(a2 + a3) - d_far(a1)           >= 0
    g_near = d_near(a1) - |a2 - a3| - m_near (a2 + a3)   >= 0   (as two smooth constraints)
where d_far / d_near are the farthest / nearest distances of the paths from joint 2,
m_far = max(m, 1e-8) and m_near = max(m, clearance). The clearance keeps the fold
singularity resolved by the samples: a design folded at the path's nearest point has
torques that blow up between two samples, where the sampled objective cannot see them
(it drops to a spurious minimum on the limit itself), so the search keeps
|a2 - a3| + m (a2 + a3) at least (ds / d_near)^2 of reach below d_near, ds the longest
step between samples (clipped to [1e-6, 0.01]). The far point of a straight path is an
end point, at rest: there the objective is continuous up to the limit.

With ``torque_limits`` (a :class:`~dimopt_ros.core.task.Task`'s) every method also keeps
|tau_i(t)| <= tau_max,i on every row of every path: SLSQP (and the global search's
refinement) as smooth constraints per row and joint with their exact jacobians, DFP as
an exterior penalty. When no design meets them the search raises
:class:`~dimopt_ros.core.errors.InfeasibleError` saying which joint and by how much.

Every evaluation goes through an evaluator ``(links (D, 3), Request) -> [PathScores]``
(:mod:`dimopt_ros.core.score`): in-process by default, or the ROS graph. Each call is one
round. An evaluator that answers without gradients (although asked) switches the search
to forward finite differences (each gradient: the design and one step per variable, in
the same round).

The global search (``method='global'``) works in box coordinates z of the feasible region
(:class:`Box`): y0 = log(e), e = (a2 + a3) / s_min - 1 the stretch beyond the far limit,
and y1 = artanh(t), t = (a2 - a3) / (d_near - m_near (a2 + a3)) in (-1, 1) across the fold
limits; both are logarithmic near their limits, where the optima often sit. It evaluates a
coarse 4 x 8 grid (values only, one round), takes the best local minima of the grid
(3 basins) and refines them together with a trust-region quasi-Newton method on log U
(exact or finite-difference gradients, damped BFGS, box constraints): each round one
batch with one design per basin still running; a basin stops when its model predicts less
than ``tolerance`` (relative) of decrease, when it meets a better one, or when its model's
minimum over the whole box is worse than the best basin's value (by 0.1 %). Deep in a
logarithmic end a basin may try the box's limit itself in one step. With torque limits
the grid's best basins (penalised by their excess torque) are refined by SLSQP in box
coordinates, in lockstep, with the constraints instead. Measured (bench/bench_search.py):
39-44 evaluations and 8-12 rounds on average (at most 49 and 17) on the paper's 195 cases
and 180 varied ones, within 1e-6 of a polished dense grid on every one; 56-70 with
finite differences (at most 86).

``max_evaluations`` (0 = none) is a budget: the search stops there with the best feasible
design so far, ``converged`` False and a message saying so.

The package, read top-down: ``settings`` (SearchSettings, the search's constants),
``result`` (SearchResult and its parts), ``geometry`` (distances from joint 2, the fold's
clearance, the coordinates searched in), ``problem`` (Problem: rounds evaluated, counted
and remembered), ``local`` (SLSQP, DFP), ``global_method`` (the default global search),
``run`` (:func:`optimize`, and :func:`descent_gap`, the check of an optimum).
"""
from .geometry import Box, segment_distances, task_distances
from .global_method import coarse_grid, global_search
from .local import dfp, slsqp, slsqp_together
from .problem import Batch, Point, Problem
from .result import PathResult, Record, SearchResult
from .run import descent_gap, optimize
from .settings import (BOX_STEP, LIMIT_TOLERANCE, METHODS, BudgetExhausted, Evaluator,
                       LocalResult, SearchSettings)

__all__ = ['BOX_STEP', 'Batch', 'Box', 'BudgetExhausted', 'Evaluator', 'LIMIT_TOLERANCE',
           'LocalResult', 'METHODS', 'PathResult', 'Point', 'Problem', 'Record',
           'SearchResult', 'SearchSettings', 'coarse_grid', 'descent_gap', 'dfp',
           'global_search', 'optimize', 'segment_distances', 'slsqp', 'slsqp_together',
           'task_distances']
