"""What a search gives: its result, per path and per evaluated design (the history)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Optional, cast


@dataclass(frozen=True)
class Record:
    """One evaluated design of the history: ``objective`` is None when the design cannot
    follow a path; ``feasible`` also needs the torque limits met."""

    links: tuple[float, float, float]
    objective: Optional[float]
    feasible: bool
    stage: str

    def to_json(self) -> dict[str, Any]:
        """What ``dataclasses.asdict`` gives, without its deep copy (a run's result holds
        every record: 1.1 ms of asdict for the default run's 40)."""
        return {'links': self.links, 'objective': self.objective,
                'feasible': self.feasible, 'stage': self.stage}


@dataclass(frozen=True)
class PathResult:
    """One path's share of the optimum: its objective value, weight and peak torques."""

    objective: float
    weight: float
    peak_torque: tuple[float, float, float]     # [N m], max |tau_i| over the path
    # limit - peak per joint [N m] (inf: none)
    torque_margin: Optional[tuple[float, ...]] = None


@dataclass(frozen=True)
class SearchResult:
    """The optimum and how it was found."""

    links: tuple[float, float, float]
    ratio: float
    objective: float                 # the task's objective (weighted over its paths)
    evaluations: int                 # designs evaluated
    rounds: int                      # evaluator calls (batches)
    gradient_norm: Optional[float]   # |d objective / d free lengths| at the optimum
    converged: bool
    message: str
    method: str
    objective_name: str
    far_distance: float
    near_distance: float
    margin: float
    clearance: float                 # the fold clearance kept (see the module)
    seed: int
    settings: dict[str, Any]
    paths: tuple[PathResult, ...] = ()    # PathResult per path
    torque_limits: Optional[tuple[float, ...]] = None
    # limit - peak over the paths, per joint [N m]
    torque_margin: Optional[tuple[float, ...]] = None
    gradient: str = 'exact'          # or 'finite differences'
    history: tuple[Record, ...] = field(default=(), repr=False)

    def to_json(self, with_history: bool = True) -> dict[str, Any]:
        out: dict[str, Any] = {
            'links': list(self.links), 'ratio': self.ratio, 'objective': self.objective,
            'objective_name': self.objective_name, 'evaluations': self.evaluations,
            'rounds': self.rounds, 'converged': self.converged,
            'gradient_norm': self.gradient_norm, 'gradient': self.gradient,
            'message': self.message, 'method': self.method,
            'far_distance': self.far_distance, 'near_distance': self.near_distance,
            'margin': self.margin, 'clearance': self.clearance, 'seed': self.seed,
            'settings': self.settings, 'paths': []}
        for p in self.paths:
            row: dict[str, Any] = {'objective': p.objective, 'weight': p.weight,
                                   'peak_torque': list(p.peak_torque)}
            if p.torque_margin is not None:
                row['torque_margin'] = _finite(p.torque_margin)
            out['paths'].append(row)
        if self.torque_limits is not None:      # a joint without a limit: null
            out['torque_limits'] = _finite(self.torque_limits)
            assert self.torque_margin is not None   # set with the limits
            out['torque_margin'] = _finite(self.torque_margin)
        if with_history:
            out['history'] = [r.to_json() for r in self.history]
        return out


def _finite(values: Iterable[float]) -> list[Optional[float]]:
    return [float(v) if math.isfinite(v) else None for v in values]


def _triple(values: Iterable[Any]) -> tuple[float, float, float]:
    """Three values (a design's lengths, a joint triple) as a tuple of floats."""
    return cast('tuple[float, float, float]', tuple(map(float, values)))
