"""The paths the optimiser knows, by id: from ``dimopt/path`` (any node's CartesianPath),
from ``dimopt/path_input`` (another planner's nav_msgs/Path, given an id) and from
Optimize goals. Bounded (the oldest forgotten first); thread-safe: paths come from the
executor, runs wait for theirs in the worker thread.
"""
from __future__ import annotations

import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Callable, Optional

from ..core.errors import DimoptError
from ..core.trajectory import Path


@dataclass(frozen=True)
class KnownPath:
    path_id: str
    path: Path
    digest: str
    raw: bytes               # its CDR bytes (recorded with each run on it)
    source: str
    frame_id: str


class PathBook:
    def __init__(self, max_paths: int, changed: Callable[[], None] = lambda: None) -> None:
        self._paths: OrderedDict = OrderedDict()
        self._max = max_paths
        self._cond = threading.Condition()
        self._changed = changed

    def add(self, entry: KnownPath) -> bool:
        """Keep ``entry`` (a path id seen again with other arrays replaces the old one; the
        same path heard again, e.g. our own republication, keeps its source); True if it
        is new."""
        with self._cond:
            old = self._paths.pop(entry.path_id, None)
            if old is not None and old.digest == entry.digest:
                entry = old
            self._paths[entry.path_id] = entry
            while len(self._paths) > self._max:
                self._paths.popitem(last=False)
            self._cond.notify_all()
        new = old is None or old.digest != entry.digest
        if new:
            self._changed()
        return new

    def get(self, path_id: str) -> Optional[KnownPath]:
        with self._cond:
            return self._paths.get(path_id)

    def entries(self) -> list:
        with self._cond:
            return list(self._paths.values())

    def wait(self, ids, timeout: float, cancelled: Callable[[], bool]) -> list:
        """The paths ``ids``, waiting up to ``timeout`` seconds for those not known yet;
        raises DimoptError naming the missing ones."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                missing = [i for i in ids if i not in self._paths]
                if not missing:
                    return [self._paths[i] for i in ids]
                left = deadline - time.monotonic()
                if left <= 0 or cancelled():
                    raise DimoptError(
                        f'no path {", ".join(map(repr, missing))} on dimopt/path within '
                        f'{timeout:g} s (known: {", ".join(self._paths) or "none"})')
                self._cond.wait(min(left, 0.1))
