"""Optimize action goals (and RunSettings) from the core's values: what a client of the
optimiser sends - ``dimopt sweep --graph``, the benchmarks, the tests, any rclpy program."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Iterable, Optional, Sequence

from dimopt_msgs.action import Optimize
from dimopt_msgs.msg import RunSettings

from .paths import path_to_msg

if TYPE_CHECKING:
    from ..core.evaluate import Material
    from ..core.search import SearchSettings
    from ..core.trajectory import Path


def run_settings(search: Optional[SearchSettings] = None, material: Optional[Material] = None,
                 torque_limits: Optional[Sequence[float]] = None,
                 **fields: Any) -> RunSettings:
    """A RunSettings setting every field of ``search`` (SearchSettings) and ``material``
    given (None: left unset), the torque limits (inf or 0: none on that joint) and any
    message ``fields``."""
    msg = RunSettings()
    if search is not None:
        msg.method, msg.objective_name = search.method, search.objective
        msg.a1, msg.margin, msg.seed = float(search.a1), float(search.margin), int(search.seed)
        msg.optimize_a1 = int(bool(search.optimize_a1))
        msg.max_evaluations = int(getattr(search, 'max_evaluations', 0))
    if material is not None:
        msg.elbow, msg.gravity = material.elbow, float(material.gravity)
        msg.mass_per_length, msg.radius = float(material.mass_per_length), float(material.radius)
        msg.payload_mass = float(material.payload_mass)
        msg.payload_inertia = [float(v) for v in material.payload_inertia]
    if torque_limits is not None:
        msg.torque_limits = [0.0 if not math.isfinite(v) else float(v) for v in torque_limits]
    for k, v in fields.items():
        setattr(msg, k, v)
    return msg


def goal(run_id: str = '', paths: Iterable[Path] = (), weights: Iterable[float] = (),
         settings: Optional[RunSettings] = None, path_ids: Iterable[str] = (),
         frame_id: str = 'base_link') -> Optimize.Goal:
    """A goal with ``paths`` (core Paths, given ids ``<run id>-p<k>``) and/or ``path_ids``."""
    msgs = [path_to_msg(p, f'{run_id or "goal"}-p{k + 1}', frame_id)
            for k, p in enumerate(paths)]
    return Optimize.Goal(run_id=run_id, path_ids=list(path_ids), paths=msgs,
                         weights=[float(w) for w in weights],
                         settings=settings or RunSettings())
