"""Where a recording may be written: only inside ``bag_dir``, as ``<run id>.mcap``, created
exclusively (never overwriting, never following a symbolic link), with room reserved.
"""
from __future__ import annotations

import errno
import os

from ..wire.names import safe_id
from .errors import RecordingError


def recording_path(bag_dir: str, run_id: str) -> str:
    """``<bag_dir>/<run id>.mcap``, the run id a safe name component and the result inside
    the resolved ``bag_dir``; raises InvalidParameterError (run id) or RecordingError."""
    safe_id('run_id', run_id)
    if not bag_dir or '\x00' in bag_dir:
        raise RecordingError(f'bag_dir={bag_dir!r}: not a folder name')
    root = os.path.realpath(bag_dir)
    path = os.path.join(root, f'{run_id}.mcap')
    if os.path.dirname(os.path.realpath(path)) != root:
        raise RecordingError(f'run_id={run_id!r}: its file would not lie inside {root}')
    return path


def create_exclusive(path: str, reserve: int = 0) -> int:
    """Create ``path`` (and its folder) exclusively, as a new regular file, and reserve
    ``reserve`` bytes for it (so that a full disk is found now, not mid-run); the open file
    descriptor. Raises RecordingError with the reason."""
    folder = os.path.dirname(path)
    try:
        os.makedirs(folder, exist_ok=True)
        if not os.path.isdir(folder):
            raise NotADirectoryError(errno.ENOTDIR, 'not a folder', folder)
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW
                     | getattr(os, 'O_CLOEXEC', 0), 0o644)
    except OSError as e:
        raise RecordingError(f'cannot record to {path}: {e.strerror or e}') from None
    if reserve > 0:
        try:
            os.posix_fallocate(fd, 0, reserve)
        except OSError as e:
            if e.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
                os.close(fd)
                try:
                    os.unlink(path)
                except OSError:
                    pass
                raise RecordingError(f'cannot record to {path}: {e.strerror} (reserving '
                                     f'{reserve / 1e6:.1f} MB for the run)') from None
            # a file system without fallocate: nothing reserved, writes report errors
    return fd
