"""The C allocator's settings for the kernel's many short-lived arrays."""
from __future__ import annotations

import ctypes
import os

ALLOCATOR_ENV = 'DIMOPT_MALLOC_TUNING'   # '0': leave the C allocator's settings alone


def tune_allocator(keep: int = 32 << 20, heap_below: int = 16 << 20) -> bool:
    """Let glibc's malloc keep up to ``keep`` bytes of freed memory at the top of its
    heaps (M_TRIM_THRESHOLD) and serve blocks up to ``heap_below`` bytes from them
    (M_MMAP_THRESHOLD). Returns whether it applied (glibc only; a no-op elsewhere).

    Why: the kernel's temporaries are tens to hundreds of kB (3 D N complex numbers for
    the gradient). With glibc's default thresholds (128 kB, adapted only after a larger
    block has been freed) each evaluation gives such blocks back to the system and takes
    them again, and every page is faulted in anew: on this project's virtual machines
    that doubles the time of an evaluation with the gradient at N = 1000 and triples it
    for 50 designs at N = 101 (``bench/bench_core.py`` prints both). The programs of
    dimopt_ros (the nodes, ``dimopt``, the benchmarks) call it at their start; a program
    of yours that evaluates many designs may too.
    """
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError, TypeError):     # not glibc (or no C library)
        return False
    M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
    return bool(mallopt(M_TRIM_THRESHOLD, int(keep))) and \
        bool(mallopt(M_MMAP_THRESHOLD, int(heap_below)))


def tune_allocator_unless_disabled() -> bool:
    """:func:`tune_allocator` unless the environment variable ``DIMOPT_MALLOC_TUNING`` is
    ``0``."""
    return os.environ.get(ALLOCATOR_ENV, '1') != '0' and tune_allocator()
