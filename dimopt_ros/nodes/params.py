"""Node parameters declared from the settings dataclasses (:mod:`dimopt_ros.core.settings`):
one declaration gives the parameter's type, description, range and validation, the same
as the core's (``ros2 param describe`` shows them; a bad ``ros2 param set`` is refused
with the core's reason).
"""
from __future__ import annotations

import sys
from typing import Iterable, Optional

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..core.settings import kind_of, specs

BIG = sys.float_info.max


def descriptor(name: str, spec, kind: type, read_only: bool = False) -> ParameterDescriptor:
    d = ParameterDescriptor(name=name, description=spec.describe(), read_only=read_only)
    if spec.choices:
        d.additional_constraints = f'one of: {", ".join(spec.choices)}'
    if kind is float and (spec.lo is not None or spec.hi is not None):
        d.floating_point_range = [FloatingPointRange(
            from_value=-BIG if spec.lo is None else float(spec.lo),
            to_value=BIG if spec.hi is None else float(spec.hi), step=0.0)]
    elif kind is int and (spec.lo is not None or spec.hi is not None):
        d.integer_range = [IntegerRange(
            from_value=-2 ** 63 if spec.lo is None else int(spec.lo),
            to_value=2 ** 63 - 1 if spec.hi is None else int(spec.hi), step=0)]
    return d


def to_param(value, kind: type):
    """A settings value as a parameter value (None: an unset double array)."""
    if kind is tuple:
        return Parameter.Type.DOUBLE_ARRAY if value is None else [float(v) for v in value]
    return value


def from_param(value, kind: type):
    """A parameter value as a settings value (an unset or empty array: None)."""
    if kind is tuple:
        return None if value is None or len(value) == 0 else tuple(float(v) for v in value)
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def declare_settings(node: Node, cls, names: Optional[Iterable[str]] = None,
                     defaults: Optional[dict] = None) -> list[str]:
    """Declare a parameter for each settings field of dataclass ``cls`` (or the fields
    ``names``), with the dataclass's defaults unless ``defaults`` says otherwise; the
    names declared."""
    import dataclasses
    fields = {f.name: f for f in dataclasses.fields(cls)}
    out = []
    for name, spec in specs(cls).items():
        if names is not None and name not in names:
            continue
        kind = kind_of(cls, name)
        default = (defaults or {}).get(name, fields[name].default)
        node.declare_parameter(name, to_param(default, kind), descriptor(name, spec, kind))
        out.append(name)
    return out


def values(node: Node, cls, names: Iterable[str], changes=()) -> dict:
    """Current values of parameters ``names`` (settings of ``cls``) as settings values,
    with ``changes`` (a list of Parameter about to be set) applied."""
    new = {p.name: p.value for p in changes}

    def current(name: str):
        try:
            return node.get_parameter(name).value
        except ParameterUninitializedException:     # an unset array: None
            return None
    return {n: from_param(new[n] if n in new else current(n), kind_of(cls, n))
            for n in names}


def refuse(reason: str) -> SetParametersResult:
    return SetParametersResult(successful=False, reason=reason)


def accept() -> SetParametersResult:
    return SetParametersResult(successful=True)


def refuse_start_only(params, names) -> Optional[SetParametersResult]:
    """The refusal of a parameter change that sets one of ``names`` (the settings a node's
    subscriptions, publishers, servers or threads are made with: a change at run time
    would be accepted and ignored), or None."""
    fixed = [p.name for p in params if p.name in names]
    if fixed:
        return refuse(f'{fixed[0]} is set at start-up only (--ros-args -p {fixed[0]}:=...)')
    return None
