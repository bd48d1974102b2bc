"""The joint-state stream: one sensor_msgs/JointState per row of a profile (position,
velocity, effort = torque), as CDR bytes built for all rows at once (every row of one
frame id has the same layout: one template, the values filled in by numpy).

The dynamics node publishes it (while someone listens); the recorder builds the same
bytes from the answers it records.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .cdr import CdrWriter

JOINT_NAMES = ('joint1', 'joint2', 'joint3')


def joint_state_rows(frame_id: str, stamps_ns: ArrayLike, q: ArrayLike, qd: ArrayLike,
                     tau: ArrayLike) -> list[bytes]:
    """One JointState's CDR bytes per row: stamped ``stamps_ns`` (N,) [ns], ``q``, ``qd``,
    ``tau`` (N, 3); ``header.frame_id`` = ``frame_id`` (``<run id>/<candidate id>``)."""
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    n = stamps.shape[0]
    if n == 0:
        return []
    w = CdrWriter()
    w.header(0, frame_id)
    w.u32(len(JOINT_NAMES))
    for name in JOINT_NAMES:
        w.string(name)
    offsets = []
    for _ in range(3):
        w.f64_sequence(np.zeros(3))
        offsets.append(len(w.buf) - 24)
    template = np.frombuffer(w.bytes(), dtype=np.uint8)
    layout = np.dtype({'names': ['sec', 'nsec', 'position', 'velocity', 'effort'],
                       'formats': ['<i4', '<u4', ('<f8', 3), ('<f8', 3), ('<f8', 3)],
                       'offsets': [4, 8, *offsets], 'itemsize': template.size})
    rows: NDArray[np.uint8] = np.empty((n, template.size), dtype=np.uint8)
    rows[:] = template
    fields = rows.view(layout)[:, 0]
    fields['sec'], fields['nsec'] = np.divmod(stamps, 10 ** 9)
    for name, values in (('position', q), ('velocity', qd), ('effort', tau)):
        fields[name] = np.asarray(values, dtype=float).reshape(n, 3)
    return [r.tobytes() for r in rows]


def row_stamps(start_ns: int, times: ArrayLike) -> NDArray[np.int64]:
    """[ns] the stamps of a stream starting at ``start_ns``: + each row's time."""
    return int(start_ns) + np.round(np.asarray(times, dtype=float) * 1e9).astype(np.int64)
