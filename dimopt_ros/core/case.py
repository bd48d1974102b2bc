"""A whole optimisation case: the path, the arm's material and the search settings.

One frozen value that the CLI, the nodes and the recorder share, with a JSON form.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

from .evaluate import Material
from .search import Problem, SearchResult, SearchSettings, optimize
from .trajectory import PathSpec, make_path


@dataclass(frozen=True)
class Case:
    path: PathSpec
    material: Material = field(default_factory=Material)
    search: SearchSettings = field(default_factory=SearchSettings)

    def to_dict(self) -> dict:
        return {'path': asdict(self.path), 'material': asdict(self.material),
                'search': asdict(self.search)}

    @classmethod
    def from_dict(cls, d: dict) -> 'Case':
        search = dict(d.get('search', {}))
        for key in ('a1_bounds', 'initial'):
            if search.get(key) is not None:
                search[key] = tuple(search[key])
        path = dict(d['path'])
        return cls(PathSpec(**path), Material(**d.get('material', {})),
                   SearchSettings(**search))

    def problem(self, evaluator=None) -> Problem:
        return Problem(make_path(self.path), self.material, self.search, evaluator)

    def solve(self, evaluator=None) -> SearchResult:
        """Run the search in-process (or through ``evaluator``)."""
        return optimize(self.problem(evaluator))
