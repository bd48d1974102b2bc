"""The paper's studies as families of cases, with every value the paper leaves open.

The paper (Cho & Moon 1988) gives neither the start point, nor the directions behind its
path numbers, nor the task time, the number of intervals or g (METHOD.md). What this
module assumes is in :data:`ASSUMPTIONS` and is printed and saved with every sweep.

Directions are angles phi in the horizontal plane through the start point, measured from
the radial direction towards the z0 axis: phi = 0 moves radially inwards, 90 degrees
circumferentially, 180 degrees radially outwards. Only 0 .. 180 is swept: paths symmetric
about the line from the start point to the z axis give equal values (the paper).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..core.case import Case
from ..core.evaluate import Material
from ..core.search import SearchSettings
from ..core.task import Task
from ..core.trajectory import PathSpec

ASSUMPTIONS: dict[str, dict[str, Any]] = {
    'paper-figures': {
        'what': 'Figs 6-9: objective and a3/a2 vs path direction, no gravity',
        'start': '(1.5, 0, Z) m, Z in {0.5, 1.0, 1.5}', 'path length': '1 m',
        'directions': 'phi = 0, 15, ..., 180 deg from radially inwards (0) through '
                      'circumferential (90) to radially outwards (180)',
        'profile': 'triangular, T = 1 s', 'samples': 'N = 101', 'a1': '1 m', 'g': '0',
        'search': 'global (grid + SLSQP), margin 0'},
    'paper-tables': {
        'what': 'Tables 1-3: a3/a2 and objective with gravity, path lengths 1, 2, 3; '
                'Table 4: XZ-plane paths up and down',
        'start': '(3.5, 0, Z) m, Z in {0, 0.5, 1, 1.5, 2} (far enough out that a 3 m '
                 'radial path towards z0 stays clear of it)',
        'path numbers 1-6': 'phi = 90, 72, 54, 36, 18, 0 deg: path 1 circumferential, path '
                            '6 radially inwards',
        'Table 4 paths 1-11': 'in the XZ plane from (3.5, 0, 1), elevation 18 (k - 1) deg: '
                              'path 1 radially outwards, 6 vertical, 11 radially inwards; '
                              'case A up (+z), case B down (-z)',
        'profile': 'triangular, T = 1 s', 'samples': 'N = 101', 'a1': '1 m',
        'g': '9.81 m/s^2 along -z0', 'search': 'global (grid + SLSQP), margin 0'},
}


@dataclass(frozen=True)
class StudyCase:
    """One case of a sweep: an id, its labels (for tables and plots) and the case."""

    case_id: str
    labels: dict
    case: Case


def direction(start, phi_deg: float) -> tuple:
    """Unit direction at ``start`` for angle phi from the radial-inward direction."""
    r = math.hypot(start[0], start[1])
    inward = (-start[0] / r, -start[1] / r)
    tangent = (-inward[1], inward[0])
    p = math.radians(phi_deg)
    return (math.cos(p) * inward[0] + math.sin(p) * tangent[0],
            math.cos(p) * inward[1] + math.sin(p) * tangent[1], 0.0)


def _case(start, d, length, gravity, samples=101) -> Case:
    goal = tuple(s + length * c for s, c in zip(start, d))
    return Case(Task.of(PathSpec(tuple(start), goal, duration=1.0, samples=samples)),
                Material(gravity=gravity), SearchSettings())


def paper_figures(reduced: bool = False) -> list[StudyCase]:
    heights = (1.0,) if reduced else (0.5, 1.0, 1.5)
    phis = range(0, 181, 45 if reduced else 15)
    out = []
    for z in heights:
        start = (1.5, 0.0, z)
        for phi in phis:
            out.append(StudyCase(f'fig-z{z:g}-phi{phi}', {'study': 'figures', 'Z': z,
                                                          'phi': phi, 'length': 1.0},
                                 _case(start, direction(start, phi), 1.0, 0.0,
                                       51 if reduced else 101)))
    return out


def paper_tables(reduced: bool = False) -> list[StudyCase]:
    out = []
    lengths = (1.0,) if reduced else (1.0, 2.0, 3.0)
    heights = (0.0, 1.0) if reduced else (0.0, 0.5, 1.0, 1.5, 2.0)
    for length in lengths:
        for z in heights:
            start = (3.5, 0.0, z)
            for k in range(1, 7):
                phi = 90 - 18 * (k - 1)
                out.append(StudyCase(
                    f'table-L{length:g}-z{z:g}-path{k}',
                    {'study': 'tables', 'length': length, 'Z': z, 'path': k, 'phi': phi},
                    _case(start, direction(start, phi), length, 9.81,
                          51 if reduced else 101)))
    for length in lengths:
        for up in (True, False):
            for k in range(1, 12):
                a = math.radians(18 * (k - 1))
                d = (math.cos(a), 0.0, math.sin(a) if up else -math.sin(a))
                out.append(StudyCase(
                    f'table4-L{length:g}-{"A" if up else "B"}-path{k}',
                    {'study': 'table4', 'length': length, 'case': 'A' if up else 'B',
                     'path': k},
                    _case((3.5, 0.0, 1.0), d, length, 9.81, 51 if reduced else 101)))
    return out


def paper(reduced: bool = False) -> list[StudyCase]:
    """The whole paper study: the figures' direction fans and the tables."""
    return paper_figures(reduced) + paper_tables(reduced)


ASSUMPTIONS['paper'] = {'figures': ASSUMPTIONS['paper-figures'],
                        'tables': ASSUMPTIONS['paper-tables']}
PRESETS = {'paper': paper, 'paper-figures': paper_figures, 'paper-tables': paper_tables}
