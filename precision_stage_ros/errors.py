"""The package's one exception hierarchy.

Every error a user can cause (a bad parameter, a missing file, a log that is
not MCAP) is a :class:`PrecisionStageError`. Messages carry the offending
value, so the CLI can print them on one line without a traceback.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol


class PrecisionStageError(Exception):
    """Base class of every error this package raises on purpose."""


class ConfigError(PrecisionStageError):
    """A parameter file or parameter value is invalid."""


class LogError(PrecisionStageError):
    """An MCAP log cannot be written or read as this package expects."""


class _Described(Protocol):
    def describe(self) -> str: ...


class DamagedLog(LogError):
    """A log part of which fails its checksum: named, never read as another run."""

    def __init__(self, path: object, damage: Sequence[_Described]):
        self.path = path
        self.damage = tuple(damage)
        more = f" (and {len(damage) - 1} more damaged part(s))" if len(damage) > 1 else ""
        super().__init__(f"log {str(path)!r} is damaged: {damage[0].describe()}{more}")


class PipelineError(PrecisionStageError):
    """A multi-process ROS run failed (a node crashed or timed out)."""


class OutputError(PrecisionStageError):
    """A result file (CSV, plot) cannot be written."""


class DivergedError(PrecisionStageError):
    """A simulated run left the floating-point range: the loop is unstable there."""
