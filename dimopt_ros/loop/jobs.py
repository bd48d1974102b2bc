"""Runs asked for (a dimopt_msgs/RunRequest, an Optimize goal, ``autostart``) turned into
:class:`RunConfig` values, every field checked: the run id a safe name, path ids known to
be safe, weights > 0, settings within their bounds (the core's), unset fields taken from
the node's parameters. ROS-free except for reading the message objects' fields.
"""
from __future__ import annotations

import math
import threading
import time
import uuid
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Optional

from ..core.errors import InvalidParameterError
from ..core.evaluate import Material
from ..core.search import SearchSettings
from ..wire.names import safe_id
from .config import MESSAGE_NAMES, LoopSettings, run_settings_fields

# RunSettings field -> (settings class, field); UNSET = -1 for numbers, '' for strings
MESSAGE_FIELDS = {MESSAGE_NAMES.get(f, f): (c, f) for c, f in run_settings_fields()}
UNSET = -1
MAX_PATHS = 32          # paths of one task, at most


def new_run_id() -> str:
    return f'run-{time.strftime("%Y%m%d-%H%M%S")}-{uuid.uuid4().hex[:6]}'


def overrides_from_msg(s) -> dict:
    """The fields a RunSettings message sets: ``{(class, field): value}``; NaN, infinite
    or out-of-range values are refused (never taken as "unset")."""
    out: dict[tuple[type, str], Any] = {}
    for name, key in MESSAGE_FIELDS.items():
        v = getattr(s, name)
        if isinstance(v, str):
            if v:
                out[key] = v
        elif name == 'optimize_a1':
            if v not in (UNSET, 0, 1):
                raise InvalidParameterError(f'settings.{name}', v, 'must be -1 (unset), 0 or 1')
            if v != UNSET:
                out[key] = bool(v)
        elif hasattr(v, '__len__'):
            if len(v):
                out[key] = tuple(float(x) for x in v)
        else:
            if isinstance(v, float) and not math.isfinite(v):
                raise InvalidParameterError(f'settings.{name}', v,
                                            f'must be finite (or {UNSET}: unset)')
            if v != UNSET:
                out[key] = v
    return out


@dataclass(frozen=True)
class RunConfig:
    """Everything one run needs: what to optimise and how."""

    run_id: str
    path_ids: tuple = ()            # () = the trajectory node's current paths
    weights: tuple = ()             # () = all 1 (or the trajectory node's)
    goal_paths: tuple = ()          # paths given with an Optimize goal: (id, Path, bytes)
    search: SearchSettings = field(default_factory=SearchSettings)
    material: Material = field(default_factory=Material)
    loop: LoopSettings = field(default_factory=LoopSettings)

    def settings_json(self) -> dict:
        from dataclasses import asdict
        return {'search': asdict(self.search), 'material': asdict(self.material),
                'torque_limits': list(self.loop.torque_limits)}


def make_config(run_id: str, path_ids, weights, overrides: dict, params: dict,
                goal_paths: tuple = ()) -> RunConfig:
    """A run's configuration from the node's parameters ``params`` (``{class: {field:
    value}}``) and a request's ``overrides``; raises InvalidParameterError naming the
    field."""
    run_id = safe_id('run_id', run_id) if run_id else new_run_id()
    ids = tuple(path_ids)
    for k, pid in enumerate(ids):
        safe_id(f'path_ids[{k}]', pid)
    count = len(ids) + len(goal_paths)
    if count > MAX_PATHS:
        raise InvalidParameterError('path_ids', count, f'a task holds at most {MAX_PATHS} '
                                    'paths')
    w = tuple(float(x) for x in weights)
    if w and len(w) != count:
        raise InvalidParameterError('weights', list(w), f'must be one weight per path ({count})'
                                    ' or none')
    for k, x in enumerate(w):
        if not (math.isfinite(x) and x > 0):
            raise InvalidParameterError(f'weights[{k}]', x, 'must be finite and > 0')
    built: dict[type, Any] = {}
    for cls in (SearchSettings, Material, LoopSettings):
        values = dict(params.get(cls, {}))
        for (c, name), v in overrides.items():
            if c is cls:
                values[name] = v
        try:
            built[cls] = cls(**values)
        except InvalidParameterError as e:
            named = next((n for n, (c, f) in MESSAGE_FIELDS.items()
                          if c is cls and f == e.field.split('[')[0]), e.field)
            raise InvalidParameterError(f'settings.{named}', e.value, e.reason) from None
    return RunConfig(run_id, ids, w, tuple(goal_paths), built[SearchSettings],
                     built[Material], built[LoopSettings])


class Job:
    """A run waiting or running: its config, who to tell of its progress and end."""

    def __init__(self, config: Optional[RunConfig],
                 on_done: Callable[[object], None] = lambda result: None,
                 on_feedback: Optional[Callable] = None, run_id: str = '') -> None:
        self.config = config
        self.run_id = config.run_id if config is not None else run_id
        self.answered = threading.Event()
        # the requester holds the result: set by on_done, or by the requester itself when
        # ``deferred_delivery`` (an action goal: once its execute callback resumed)
        self.delivered = threading.Event()
        self.deferred_delivery = False
        self._on_done = on_done
        self.on_feedback = on_feedback
        self.cancelled = threading.Event()
        self.session = None               # while it runs

    def on_done(self, result) -> None:
        """Tell the requester the run's result (once; later calls are ignored)."""
        if not self.answered.is_set():
            self.answered.set()
            self._on_done(result)
            if not self.deferred_delivery:
                self.delivered.set()

    @classmethod
    def failed(cls, run_id: str) -> 'Job':
        """A request that cannot become a run (refused with the reason)."""
        return cls(None, run_id=run_id if isinstance(run_id, str) else '')

    def cancel(self, why: str = 'cancelled', outcome: str = 'cancelled') -> None:
        """End the run (``outcome`` cancelled, or interrupted: the node shuts down)."""
        self.why, self.outcome = why, outcome
        self.cancelled.set()
        session = self.session
        if session is not None:
            session.cancel(why)


def with_run_id(config: RunConfig, run_id: str) -> RunConfig:
    return replace(config, run_id=run_id)
