"""Enumerations of the controller's operating modes."""

from __future__ import annotations

from enum import Enum


class ControlMode(str, Enum):
    """How the controller treats its parameter estimates."""

    FIXED = "fixed"
    """The nominal estimates θ₀ are used and never adapted."""

    ADAPTIVE = "adaptive"
    """The Slotine–Li normalised-gradient update with projection and leakage."""

    def __str__(self) -> str:
        return self.value
