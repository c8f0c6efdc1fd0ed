"""A result's ``--json`` fields that are its own attributes under their own names."""

from __future__ import annotations

from typing import Any


def own_fields(result: object, *names: str) -> dict[str, Any]:
    """``{name: result.name}`` for each name, in the order given."""
    return {name: getattr(result, name) for name in names}
