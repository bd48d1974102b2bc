"""Declaring node parameters with descriptors (description, type, range) in one call."""
from __future__ import annotations

from typing import Optional

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.node import Node


def declare(node: Node, name: str, default, description: str,
            lo: Optional[float] = None, hi: Optional[float] = None,
            read_only: bool = False):
    """Declare ``name`` with a descriptor; a numeric range when ``lo``/``hi`` are given."""
    d = ParameterDescriptor(name=name, description=description, read_only=read_only)
    if lo is not None and hi is not None:
        if isinstance(default, bool):
            pass
        elif isinstance(default, int):
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        elif isinstance(default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                         to_value=float(hi), step=0.0)]
    return node.declare_parameter(name, default, d).value


def values(node: Node, names, overrides=()) -> dict:
    """Current values of ``names``, with ``overrides`` (a list of Parameter) applied."""
    out = {n: node.get_parameter(n).value for n in names}
    for p in overrides:
        if p.name in out:
            out[p.name] = p.value
    return out


def refuse(reason: str) -> SetParametersResult:
    return SetParametersResult(successful=False, reason=reason)


def accept() -> SetParametersResult:
    return SetParametersResult(successful=True)
