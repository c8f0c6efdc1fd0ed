"""The package's one exception hierarchy.

Every error a user can cause (a bad parameter, a missing file, a log that is
not MCAP) is a :class:`PrecisionStageError`. Messages carry the offending
value, so the CLI can print them on one line without a traceback.
"""

from __future__ import annotations


class PrecisionStageError(Exception):
    """Base class of every error this package raises on purpose."""


class ConfigError(PrecisionStageError):
    """A parameter file or parameter value is invalid."""


class LogError(PrecisionStageError):
    """An MCAP log cannot be written or read as this package expects."""


class PipelineError(PrecisionStageError):
    """A multi-process ROS run failed (a node crashed or timed out)."""


class OutputError(PrecisionStageError):
    """A result file (CSV, plot) cannot be written."""
