"""A whole optimisation case: the task (its paths, weights and torque limits), the arm's
material and the search settings.

One frozen value that the CLI, the nodes and the recorder share, with a JSON form.
``Case(PathSpec(...), Material(...), SearchSettings(...))`` is a task of one path.
"""
from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Optional

from .errors import InvalidParameterError
from .evaluate import Material
from .search import Problem, SearchResult, SearchSettings, optimize
from .task import Task, _spec_from_dict
from .trajectory import PathSpec

LEGACY_SEARCH_KEYS = ('grid', 'random_points', 'refine')   # settings of the former global


def _known(cls: type, d: dict[str, Any], where: str) -> dict[str, Any]:
    names = {f.name for f in dataclasses.fields(cls) if not f.name.startswith('_')}
    for key in d:
        if key not in names:
            raise InvalidParameterError(f'{where}.{key}', d[key], 'unknown setting')
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


@dataclass(frozen=True)
class Case:
    """``task``: a :class:`Task`, or one :class:`PathSpec` (or sampled Path)."""

    task: Task
    material: Material = field(default_factory=Material)
    search: SearchSettings = field(default_factory=SearchSettings)

    def __post_init__(self) -> None:
        object.__setattr__(self, 'task', Task.of(self.task))
        if not isinstance(self.material, Material):
            raise InvalidParameterError('material', type(self.material).__name__,
                                        'must be a Material')
        if not isinstance(self.search, SearchSettings):
            raise InvalidParameterError('search', type(self.search).__name__,
                                        'must be SearchSettings')

    @classmethod
    def single(cls, spec: PathSpec, material: Material = Material(),
               search: SearchSettings = SearchSettings(),
               torque_limits: Optional[tuple[float, ...]] = None) -> 'Case':
        """A case of one path (with optional torque limits [N m])."""
        return cls(Task.of(spec, torque_limits), material, search)

    @property
    def path(self) -> Optional[PathSpec]:
        """The spec of the first path (the path of a one-path case)."""
        return self.task.specs()[0]

    def to_dict(self) -> dict[str, Any]:
        out = {'task': self.task.to_dict(), 'material': asdict(self.material),
               'search': asdict(self.search)}
        if len(self.task) == 1 and self.path is not None:
            out['path'] = asdict(self.path)       # the one-path form, as before
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> 'Case':
        search = {k: v for k, v in dict(d.get('search', {})).items()
                  if k not in LEGACY_SEARCH_KEYS}
        material = Material(**_known(Material, dict(d.get('material', {})), 'material'))
        settings = SearchSettings(**_known(SearchSettings, search, 'search'))
        if 'task' in d:
            task = Task.from_dict(d['task'])
        elif 'path' in d:
            task = Task.of(_spec_from_dict(d['path'], 'path'))
        else:
            raise InvalidParameterError('task', None, 'missing (task or path)')
        return cls(task, material, settings)

    def problem(self, evaluator: Optional[Callable[..., Any]] = None,
                observer: Optional[Callable[[Problem], None]] = None) -> Problem:
        return Problem(self.task, self.material, self.search, evaluator, observer)

    def solve(self, evaluator: Optional[Callable[..., Any]] = None,
              observer: Optional[Callable[[Problem], None]] = None) -> SearchResult:
        """Run the search in-process (or through ``evaluator``)."""
        return optimize(self.problem(evaluator, observer))
