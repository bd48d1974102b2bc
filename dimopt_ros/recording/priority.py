"""The recorder process's CPU priority: out of the loop's way, never starved.

While it records a run and keeps up with it, the process runs as SCHED_IDLE: Linux then
counts a CPU that runs only it as idle, and wakes the loop's threads there at once (at
nice 10 they were queued behind it, or behind their waker: 0.1 ms more per DDS hop, 4-5 %
of a run). SCHED_IDLE gets almost no CPU on a busy machine, so the process runs at nice
:data:`NICE` otherwise: from its start until the first message on time, once it falls
:data:`BEHIND` seconds behind the messages it is given (until it has caught up), to
finish a file (someone may wait for it) and once the pipe has ended (the node waits for
it to exit). Leaving SCHED_IDLE
needs CAP_SYS_NICE or an RLIMIT_NICE that allows the nice value; without either, the
process keeps nice :data:`NICE` throughout.
"""
from __future__ import annotations

import os
import time

NICE = 10            # the process's niceness when not SCHED_IDLE: the loop comes first
BEHIND = 1.0         # [s] behind the messages' stamps: back to NICE
CAUGHT_UP = 0.1      # [s] behind, at most: SCHED_IDLE again


def _may_leave_idle() -> bool:
    """Could this process switch from SCHED_IDLE back to SCHED_OTHER at nice NICE?"""
    if not hasattr(os, 'SCHED_IDLE'):
        return False
    if os.geteuid() == 0:
        return True
    try:
        import resource
        return resource.getrlimit(resource.RLIMIT_NICE)[0] >= 20 - NICE
    except (ImportError, AttributeError, OSError, ValueError):
        return False


class Priority:
    """Call :meth:`start` once (after the imports, which run at the node's priority),
    then :meth:`behind_by` for each message recorded, :meth:`urgent` when the node
    waits."""

    def __init__(self) -> None:
        self.idle = False
        self._can = False

    def start(self) -> None:
        os.nice(NICE)
        self._can = _may_leave_idle()

    def _set(self, idle: bool) -> None:
        if idle == self.idle or not self._can:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_IDLE if idle else os.SCHED_OTHER,
                                  os.sched_param(0))
        except OSError:
            self._can = False           # stays as it is: SCHED_OTHER if it never got idle
            return
        self.idle = idle

    def urgent(self) -> None:
        """The node waits for what comes next (a file to finish, the process to end)."""
        self._set(False)

    def behind_by(self, stamp_ns: int) -> None:
        """A message stamped ``stamp_ns`` [ns, wall clock] is being recorded now."""
        late = (time.time_ns() - stamp_ns) * 1e-9
        if self.idle and late > BEHIND:
            self._set(False)
        elif not self.idle and late < CAUGHT_UP:
            self._set(True)
