"""Scores of designs along one path: the objective, its gradient, the peak torques.

The search never looks at a whole :class:`~dimopt_ros.core.evaluate.Evaluation`; it asks an
*evaluator* for the scores of D designs on every path of its task:

    evaluator(links (D, 3) [m], request: Request) -> list[PathScores]   (one per path)

Each call is one *round* (one batch, shared by every dynamics node in the graph). The
in-process evaluator is :class:`InProcessEvaluator` (built on :func:`score_path`); the ROS
one is the graph's. An evaluator must fill, per path and design: ``value``, ``peak`` and
``feasible`` (and ``reasons``); ``gradient`` when ``request.gradient`` — or None if it
cannot (an evaluator of another stack without torque jacobians: the search then goes on
without derivatives, by finite differences); ``tau`` when ``request.jacobians``, with
``dtau`` if it also has the gradient (the search's torque-limit constraints use them).

:func:`scores_from_evaluation` reduces an evaluation to its scores (the graph evaluator
on received profiles, and :func:`score_path` use it); :func:`evaluate_rows` is the
chunked evaluation of a dynamics node (the rows it answers with, and their scores).
:func:`score_path` evaluates designs x samples in chunks so that the kernel's working
arrays stay below ``memory`` bytes: inverse kinematics and dynamics are independent per
sample, and the trapezoidal rule is a sum over intervals, so chunks that share their
boundary row add up to the whole integral exactly (a knot's two rows have the same time,
so a boundary inside a knot splits nothing but a zero-length interval).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from typing import Optional, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InvalidParameterError
from .evaluate import Evaluation, Material, check_links, evaluate
from .objective import OBJECTIVES, objective
from .trajectory import Path

DEFAULT_MEMORY = 256e6          # [bytes] working arrays of an evaluation, at most
# [bytes] working arrays of one kernel call, at most (whatever the bound): arrays the CPU's
# caches hold are 33-55 % faster to evaluate at N >= 10 001 than one call of all the rows
# (bench/bench_core.py part 3 prints the ablation); nothing is lost at N = 101
CALL_BYTES = 16e6
# working bytes of the kernel per (design, row), measured with tracemalloc on
# evaluate(): about 300 for the values, 1150 with the exact gradient; with a margin
BYTES_VALUE = 450
BYTES_GRADIENT = 1700


@dataclass(frozen=True)
class Request:
    """What the search asks of an evaluator in one round.

    ``gradient``: d value / d (a1, a2, a3); ``jacobians``: the torques of every row
    ``tau`` (and with ``gradient`` their jacobians ``dtau``) for the torque limits;
    ``objective``: the objective's name (one of ``OBJECTIVES``).
    """

    gradient: bool = False
    jacobians: bool = False
    objective: str = 'effort'

    def __post_init__(self) -> None:
        if self.objective not in OBJECTIVES:
            raise InvalidParameterError('objective', self.objective,
                                        f'must be one of {", ".join(OBJECTIVES)}')


@dataclass(frozen=True)
class PathScores:
    """Scores of D designs along one path.

    ``value`` (D,): the objective (inf where infeasible); ``gradient`` (D, 3): its
    derivatives with respect to (a1, a2, a3), or None; ``peak`` (D, 3): max over the rows
    of |tau_i| [N m] (inf where infeasible); ``feasible`` (D,); ``reasons`` (D,) why not
    ('' if feasible); only when asked: ``tau`` (D, R, 3) [N m] and ``dtau`` (D, R, 3, 3)
    [N] (d tau_i / d a_j) over the R rows of the path. ``chunks``: how many kernel calls
    the scores took (1 unless the memory bound split them).
    """

    value: NDArray[np.float64]
    gradient: Optional[NDArray[np.float64]]
    peak: NDArray[np.float64]
    feasible: NDArray[np.bool_]
    reasons: tuple[str, ...]
    tau: Optional[NDArray[np.float64]] = None
    dtau: Optional[NDArray[np.float64]] = None
    chunks: int = 1

    @property
    def designs(self) -> int:
        return int(self.value.shape[0])


def scores_from_evaluation(ev: Evaluation, objective_name: str, gradient: bool = False,
                           jacobians: bool = False) -> PathScores:
    """The scores of an evaluation: objective ``objective_name`` (and its gradient if
    asked and the evaluation has the jacobians), peak torques, and with ``jacobians`` the
    per-row torques (and their jacobians when there are some)."""
    want = gradient and ev.dtau is not None
    vals, grads = objective(objective_name, ev.times, ev.tau, ev.qd,
                            ev.dtau if want else None, ev.dqd if want else None)
    feasible = np.asarray(ev.feasible, dtype=bool) & np.isfinite(vals)
    peak = np.max(np.abs(ev.tau), axis=1) if ev.tau.shape[1] else np.zeros((len(vals), 3))
    peak = np.where(feasible[:, None], peak, np.inf)
    vals = np.where(feasible, vals, np.inf)
    if grads is not None:
        grads = np.where(feasible[:, None], grads, 0.0)
    return PathScores(vals, grads if want else None, peak, feasible, tuple(ev.reasons),
                      ev.tau if jacobians else None,
                      ev.dtau if (jacobians and want) else None)


def _rows(path: Path, a: int, b: int) -> Path:
    """Rows a .. b - 1 of ``path`` as a path of their own (cached: the chunks of a path
    are the same every round, and so is their geometry)."""
    key = ('rows', a, b)
    sub: Optional[Path] = path.cache.get(key)
    if sub is None:
        sub = replace(path, spec=None, times=path.times[a:b], positions=path.positions[a:b],
                      velocities=path.velocities[a:b], accelerations=path.accelerations[a:b],
                      cache={})
        path.cache[key] = sub
    return sub


def chunk_plan(designs: int, rows: int, gradient: bool, memory: float = DEFAULT_MEMORY,
               call: float = CALL_BYTES) -> tuple[int, int]:
    """``(designs per chunk, rows per chunk)`` that keep the kernel's working arrays
    below ``memory`` and ``call`` [bytes]. Row chunks overlap by one row (at least 2 rows
    each)."""
    per = BYTES_GRADIENT if gradient else BYTES_VALUE
    cap = max(int(min(memory, call) / per), 2)        # (design, row) pairs per call
    if designs * rows <= cap:
        return designs, rows
    if rows <= cap:
        return max(cap // rows, 1), rows
    return 1, cap


_SAMPLE = re.compile(r'at sample (\d+)')


def _check(objective_name: str, memory: object) -> None:
    if objective_name not in OBJECTIVES:
        raise InvalidParameterError('objective', objective_name,
                                    f'must be one of {", ".join(OBJECTIVES)}')
    if isinstance(memory, bool) or not isinstance(memory, (int, float, np.integer,
                                                           np.floating)) \
            or not math.isfinite(memory) or memory <= 0:
        raise InvalidParameterError('memory', memory, 'must be a number of bytes > 0')


def _chunked(path: Path, links: ArrayLike, material: Material, objective_name: str,
             gradient: bool, jacobians: bool, memory: float, backend: str, keep: bool,
             call: float = CALL_BYTES) -> tuple[Optional[Evaluation], PathScores]:
    """The chunk loop of :func:`score_path` and :func:`evaluate_rows`: the scores and,
    with ``keep``, the per-row arrays of an Evaluation (jacobians only with
    ``jacobians``)."""
    _check(objective_name, memory)
    links = check_links(links)
    D, R = links.shape[0], path.samples
    want = gradient and backend == 'numpy'
    ev: Optional[Evaluation]
    dc, rc = chunk_plan(D, R, want, memory, call)
    if dc >= D and rc >= R:
        ev = evaluate(path, links, material, gradient=want, backend=backend)
        scores = scores_from_evaluation(ev, objective_name, want, jacobians)
        if keep and not jacobians and ev.dtau is not None:
            ev = replace(ev, dqd=None, dtau=None)
        return (ev if keep else None), scores
    # the integrals are added over the chunks: effort for effort and rms, energy alone
    name = {'effort': 'effort', 'rms': 'effort', 'energy': 'energy', 'peak': 'peak'}[
        objective_name]
    vals = np.zeros(D)
    grads = np.zeros((D, 3)) if want else None
    peak = np.zeros((D, 3))
    feasible = np.ones(D, dtype=bool)
    reasons = [''] * D
    rows: dict[str, NDArray[np.float64]] = {}
    if keep:
        rows = {k: np.empty((D, R, 3)) for k in ('q', 'qd', 'qdd', 'tau')}
    if jacobians:
        rows['tau'] = rows.get('tau', np.empty((D, R, 3)))
        if want:
            rows['dtau'] = np.empty((D, R, 3, 3))
            if keep:
                rows['dqd'] = np.empty((D, R, 3, 3))
    starts = list(range(0, R - 1, rc - 1)) if rc < R else [0]
    chunks = 0
    for d0 in range(0, D, dc):
        d1 = min(d0 + dc, D)
        for a in starts:
            b = min(a + rc, R)
            sub = _rows(path, a, b) if (a, b) != (0, R) else path
            ev = evaluate(sub, links[d0:d1], material, gradient=want, backend=backend)
            chunks += 1
            v, g = objective(name, ev.times, ev.tau, ev.qd,
                             ev.dtau if want else None, ev.dqd if want else None)
            if name == 'peak':
                better = v > vals[d0:d1]
                vals[d0:d1] = np.where(better, v, vals[d0:d1])
                if want:
                    assert grads is not None and g is not None
                    grads[d0:d1] = np.where(better[:, None], g, grads[d0:d1])
            else:
                vals[d0:d1] += v
                if want:
                    assert grads is not None and g is not None
                    grads[d0:d1] += g
            peak[d0:d1] = np.maximum(peak[d0:d1], np.max(np.abs(ev.tau), axis=1))
            for k in np.flatnonzero(~ev.feasible):
                i = d0 + int(k)
                if feasible[i]:
                    feasible[i] = False
                    reasons[i] = _SAMPLE.sub(lambda m: f'at sample {int(m.group(1)) + a}',
                                             ev.reasons[k])
            for key, arr in rows.items():
                arr[d0:d1, a:b] = getattr(ev, key)
    if objective_name == 'rms':
        scale = 1.0 / (3.0 * (path.times[-1] - path.times[0]))
        vals = np.sqrt(vals * scale)
        if want:
            assert grads is not None
            grads = grads * (scale / (2.0 * np.maximum(vals, 1e-300)))[:, None]
    feasible &= np.isfinite(vals)
    vals = np.where(feasible, vals, np.inf)
    peak = np.where(feasible[:, None], peak, np.inf)
    if grads is not None:
        grads = np.where(feasible[:, None], grads, 0.0)
    for arr in rows.values():
        arr[~feasible] = 0.0
    scores = PathScores(vals, grads, peak, feasible, tuple(reasons), rows.get('tau')
                        if jacobians else None, rows.get('dtau'), chunks)
    ev = None
    if keep:
        ev = Evaluation(links, path.times, rows['q'], rows['qd'], rows['qdd'], rows['tau'],
                        rows.get('dqd'), rows.get('dtau'), feasible, tuple(reasons))
    return ev, scores


def score_path(path: Path, links: ArrayLike, material: Material = Material(),
               objective_name: str = 'effort', gradient: bool = False,
               jacobians: bool = False, memory: float = DEFAULT_MEMORY,
               backend: str = 'numpy', call: float = CALL_BYTES) -> PathScores:
    """Scores of designs ``links`` (D x 3 [m]) along ``path``, evaluated in chunks of
    designs and rows so that the kernel's working arrays stay below ``memory`` [bytes],
    and those of one call below ``call`` (the outputs ``tau``/``dtau``, only with
    ``jacobians``, come on top).

    Equal to ``scores_from_evaluation(evaluate(path, links, ...))`` up to rounding.
    """
    return _chunked(path, links, material, objective_name, gradient, jacobians, memory,
                    backend, False, call)[1]


def evaluate_rows(path: Path, links: ArrayLike, material: Material = Material(),
                  objective_name: str = 'effort', gradient: bool = False,
                  jacobians: bool = False, memory: float = DEFAULT_MEMORY,
                  backend: str = 'numpy') -> tuple[Evaluation, PathScores]:
    """The whole :class:`Evaluation` (q, qd, qdd, tau of every row; ``dqd``/``dtau`` only
    with ``jacobians`` and ``gradient``) and the scores, evaluated in chunks like
    :func:`score_path` (what a dynamics node answers a batch with)."""
    ev, scores = _chunked(path, links, material, objective_name, gradient, jacobians, memory,
                          backend, True)
    assert ev is not None                   # kept
    return ev, scores


class InProcessEvaluator:
    """The search's evaluator in this process: :func:`score_path` on every path.

    ``gradients=False`` makes it answer without gradients even when asked (as an
    evaluator of another stack without torque jacobians would), which switches the
    search to finite differences. ``chunks`` counts the kernel calls so far.
    """

    def __init__(self, paths: Sequence[Path], material: Material = Material(),
                 memory: float = DEFAULT_MEMORY, gradients: bool = True,
                 backend: str = 'numpy') -> None:
        self.paths = list(paths)
        self.material = material
        self.memory = memory
        self.gradients = gradients
        self.backend = backend
        self.chunks = 0

    def __call__(self, links: ArrayLike, request: Request) -> list[PathScores]:
        out = []
        for path in self.paths:
            s = score_path(path, links, self.material, request.objective,
                           request.gradient and self.gradients, request.jacobians,
                           self.memory, self.backend)
            self.chunks += s.chunks
            out.append(s)
        return out
