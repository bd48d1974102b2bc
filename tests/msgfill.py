"""Fill any ROS message with distinct non-default values, from its own field types."""
from __future__ import annotations

import importlib
import itertools

_counter = itertools.count(1)

SCALARS = {'double': float, 'float': float, 'uint32': int, 'int32': int, 'int64': int,
           'uint64': int, 'uint8': int, 'int8': int, 'uint16': int, 'int16': int}


def message_class(name: str):
    pkg, _, typ = name.partition('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), typ)


def _value(typ: str, field: str):
    n = next(_counter)
    if typ == 'string':
        return f'{field}-{n}'
    if typ == 'boolean':
        return True
    if typ in SCALARS:
        return SCALARS[typ](n % 100 + (0.25 if SCALARS[typ] is float else 0))
    if typ.startswith('sequence<') and typ.endswith('>'):
        inner = typ[len('sequence<'):-1]
        return [_value(inner, field) for _ in range(3)]
    if typ.endswith(']'):
        inner, _, size = typ[:-1].partition('[')
        return [_value(inner, field) for _ in range(int(size))]
    if '/' in typ:
        return fill(message_class(typ)())
    raise TypeError(f'no filler for {typ} ({field})')


def fill(msg):
    for field, typ in msg.get_fields_and_field_types().items():
        if typ == 'builtin_interfaces/Time':
            value = message_class(typ)(sec=next(_counter), nanosec=next(_counter) * 1000)
        else:
            value = _value(typ, field)
        setattr(msg, field, value)
    return msg
