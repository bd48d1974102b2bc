"""How to search: the settings, the search's constants and types, the budget's signal."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional, Union

import numpy as np
from numpy.typing import NDArray

from ..errors import DimoptError, InvalidParameterError
from ..objective import OBJECTIVES
from ..score import DEFAULT_MEMORY, PathScores, Request
from ..settings import check_settings, setting


METHODS = ('global', 'slsqp', 'dfp')
Evaluator = Callable[[NDArray[np.float64], Request], list[PathScores]]
Floats = NDArray[np.float64]
# what a local search returns: (free lengths x, objective, converged, message)
LocalResult = tuple[Floats, float, Union[bool, np.bool_], str]

FAR_CLEARANCE = 1e-8          # fraction of reach kept from the stretch limit, at least
MIN_CLEARANCE = 1e-6          # ... and from the fold limit (see the module's docstring)
MAX_CLEARANCE = 0.01
LIMIT_TOLERANCE = 1e-9        # relative: a design within tau_max (1 + this) meets it
E_MIN = 1e-12                 # smallest stretch e of the box coordinates
W_MAX = math.atanh(1.0 - 1e-12)
BOX_STEP = np.array([2.0, 1.0])          # z = y / BOX_STEP
GRID_LOG_E = (-8.0, -6.0, -4.0, -2.0)    # the coarse grid: log e levels ...
GRID_W = (0.4, 1.3, 2.5, 4.0)            # ... and +-artanh(t) levels
BASINS = 3
FD_STEP_Z = 1e-6              # forward-difference step in box coordinates
FD_STEP_X = 1e-7              # ... and in link lengths (relative to max(1, |x|)) [m]


@dataclass(frozen=True)
class SearchSettings:
    """How to search."""

    method: str = setting('global', 'search method', choices=METHODS)
    objective: str = setting('effort', 'objective to minimise', choices=OBJECTIVES)
    margin: float = setting(0.0, 'fraction of reach kept clear of the stretched and folded '
                            'singularities', lo=0.0, hi=0.5, hi_open=True)
    a1: float = setting(1.0, 'length of link 1 (fixed unless optimize_a1)', unit='m',
                        lo=0.0, lo_open=True, hi=100.0)
    optimize_a1: bool = setting(False, 'optimise a1 too (slsqp and dfp only)')
    a1_bounds: tuple[float, ...] = setting((0.1, 3.0), 'bounds of a1 when optimised',
                                           unit='m', lo=0.0, lo_open=True, hi=100.0)
    min_length: float = setting(0.01, 'lower bound of a2 and a3', unit='m', lo=0.0,
                                lo_open=True, hi=10.0)
    max_reach_factor: float = setting(3.0, 'a2 + a3 at most this times the farthest '
                                      'distance', lo=1.0, lo_open=True, hi=100.0)
    initial: Optional[tuple[float, ...]] = setting(
        None, 'start design of slsqp and dfp: (a2, a3), or (a1, a2, a3) with optimize_a1',
        unit='m', lo=0.0, lo_open=True, optional=True, kind=tuple)
    seed: int = setting(0, 'seed of the search (recorded; every method is deterministic)',
                        lo=0, hi=2 ** 63 - 1)
    max_iterations: int = setting(300, 'iterations of a local search', lo=1, hi=100_000)
    max_evaluations: int = setting(0, 'budget of designs evaluated (0 = none): the search '
                                   'stops there with the best feasible design so far',
                                   lo=0, hi=10 ** 9)
    tolerance: float = setting(1e-9, 'relative decrease of the objective below which a '
                               'local search has converged', lo=1e-15, hi=0.1)
    memory_mb: float = setting(DEFAULT_MEMORY / 1e6, 'working arrays of the in-process '
                               'evaluation at most', unit='MB', lo=1.0, hi=1e6)

    def __post_init__(self) -> None:
        check_settings(self)
        lo, hi = self.a1_bounds if len(self.a1_bounds) == 2 else (0.0, 0.0)
        if len(self.a1_bounds) != 2 or not lo < hi:
            raise InvalidParameterError('a1_bounds', self.a1_bounds, 'must be (lo, hi), lo < hi')
        if self.initial is not None:
            n = 3 if self.optimize_a1 else 2
            if len(self.initial) != n:
                raise InvalidParameterError('initial', self.initial, f'must hold {n} lengths')


class BudgetExhausted(DimoptError):
    """The search reached ``max_evaluations`` (caught by :func:`optimize`)."""
