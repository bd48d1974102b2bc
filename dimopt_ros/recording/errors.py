"""Errors of the recording subpackage."""
from __future__ import annotations

from ..core.errors import DimoptError


class RecordingError(DimoptError):
    """A run could not be recorded."""


class BagError(DimoptError):
    """An MCAP file cannot be read: missing, not MCAP, truncated or corrupt."""
