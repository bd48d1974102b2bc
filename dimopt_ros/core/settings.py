"""Settings declared once: each field of a settings dataclass carries its documentation,
unit and bounds, so that validation, node parameters, command-line flags and message
fields are all derived from the same declaration (and a test can compare them).

    @dataclass(frozen=True)
    class Material:
        gravity: float = setting(0.0, 'gravity along -z0', unit='m/s^2', lo=0.0, hi=1e3)

        def __post_init__(self) -> None:
            check_settings(self)

``lo``/``hi`` are inclusive unless ``lo_open``/``hi_open``; ``choices`` lists the values
a string may take. Integers are checked as integers, booleans as booleans.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Optional, Sequence

import numpy as np

from .errors import InvalidParameterError
from .validate import finite


@dataclass(frozen=True)
class Spec:
    """What one setting is: its documentation, unit and allowed values."""

    doc: str
    unit: str = ''
    lo: Optional[float] = None
    hi: Optional[float] = None
    lo_open: bool = False
    hi_open: bool = False
    choices: Optional[tuple[str, ...]] = None
    optional: bool = False          # None is allowed (means "not given")

    def describe(self) -> str:
        """The documentation with the unit and the allowed range, for help texts."""
        text = self.doc + (f' [{self.unit}]' if self.unit else '')
        if self.choices:
            text += f' ({", ".join(self.choices)})'
        elif self.lo is not None or self.hi is not None:
            lo = '-inf' if self.lo is None else f'{self.lo:g}'
            hi = 'inf' if self.hi is None else f'{self.hi:g}'
            text += f' ({"(" if self.lo_open else "["}{lo}, {hi}{")" if self.hi_open else "]"})'
        return text


def setting(default: Any, doc: str, unit: str = '', lo: Optional[float] = None,
            hi: Optional[float] = None, lo_open: bool = False, hi_open: bool = False,
            choices: Optional[Sequence[str]] = None, optional: bool = False,
            kind: Optional[type] = None) -> Any:
    """A dataclass field with its :class:`Spec` in the metadata (key ``'spec'``);
    ``kind`` (float, int, bool, str, tuple) when the default does not tell it (None)."""
    spec = Spec(doc, unit, lo, hi, lo_open, hi_open,
                tuple(choices) if choices is not None else None, optional)
    if isinstance(default, (list, dict, set)):
        raise TypeError('settings take immutable defaults (use a tuple)')
    meta: dict[str, Any] = {'spec': spec}
    if kind is not None:
        meta['kind'] = kind
    return dataclasses.field(default=default, metadata=meta)


def specs(cls_or_obj: Any) -> dict[str, Spec]:
    """``{field name: Spec}`` of the settings fields of a dataclass (class or instance)."""
    return {f.name: f.metadata['spec'] for f in dataclasses.fields(cls_or_obj)
            if 'spec' in f.metadata}


def check_value(name: str, value: Any, spec: Spec, kind: type) -> Any:
    """``value`` checked against ``spec`` and converted to ``kind`` (float, int, bool, str
    or tuple of floats); raises :class:`InvalidParameterError` naming ``name``."""
    if value is None and spec.optional:
        return None
    if kind is bool:
        if not isinstance(value, (bool, np.bool_)):
            raise InvalidParameterError(name, value, 'must be true or false')
        return bool(value)
    if kind is str:
        if not isinstance(value, str):
            raise InvalidParameterError(name, value, 'must be a string')
        if spec.choices is not None and value not in spec.choices:
            raise InvalidParameterError(name, value,
                                        f'must be one of {", ".join(spec.choices)}')
        return value
    if kind is int:
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            raise InvalidParameterError(name, value, 'must be an integer')
        value = int(value)
        _check_range(name, value, spec)
        return value
    if kind is tuple:
        try:
            items = tuple(value)
        except TypeError:
            raise InvalidParameterError(name, value, 'must be a list of numbers') from None
        each = dataclasses.replace(spec, optional=False)
        return tuple(check_value(f'{name}[{i}]', v, each, float) for i, v in enumerate(items))
    if isinstance(value, (bool, np.bool_)):
        raise InvalidParameterError(name, value, 'must be a real number')
    v = finite(name, value)
    _check_range(name, v, spec)
    return v


def _check_range(name: str, v: float, spec: Spec) -> None:
    if spec.lo is not None and (v < spec.lo or (spec.lo_open and v == spec.lo)):
        raise InvalidParameterError(name, v, f'must be {">" if spec.lo_open else ">="} '
                                    f'{spec.lo:g}')
    if spec.hi is not None and (v > spec.hi or (spec.hi_open and v == spec.hi)):
        raise InvalidParameterError(name, v, f'must be {"<" if spec.hi_open else "<="} '
                                    f'{spec.hi:g}')


def _kind(default: Any) -> type:
    if isinstance(default, bool):
        return bool
    if isinstance(default, int):
        return int
    if isinstance(default, str):
        return str
    if isinstance(default, tuple):
        return tuple
    return float


def kind_of(cls_or_obj: Any, name: str) -> type:
    """The value type of setting ``name``: bool, int, str, tuple (of floats) or float."""
    f = next(f for f in dataclasses.fields(cls_or_obj) if f.name == name)
    return f.metadata.get('kind') or _kind(f.default)


def check_settings(obj: Any) -> None:
    """Validate (and normalise, e.g. int -> float) every settings field of frozen
    dataclass instance ``obj`` in place; raises naming the first bad field."""
    for f in dataclasses.fields(obj):
        spec = f.metadata.get('spec')
        if spec is None:
            continue
        kind = f.metadata.get('kind') or _kind(f.default)
        value = check_value(f.name, getattr(obj, f.name), spec, kind)
        object.__setattr__(obj, f.name, value)
