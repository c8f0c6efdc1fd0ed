"""The encoder: deterministic nanometre noise, then quantisation
(:data:`.stage_equations.ENCODER_NOISE`, :data:`.stage_equations.ENCODER`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ..params.values import StageParams
from . import codegen
from .codegen import MATH
from .stage_equations import ENCODER, ENCODER_NOISE, encoder_constants


def encoder_arguments(stage: StageParams) -> dict[str, Any]:
    """The stage's encoder, as :class:`Encoder` (and ``encoder_constants``) take it."""
    return {
        "resolution_m": stage.encoder_resolution_m,
        "noise_sin_amplitudes_m": stage.noise_sin_amplitudes_m,
        "noise_sin_frequencies_hz": stage.noise_sin_frequencies_hz,
        "noise_cos_amplitudes_m": stage.noise_cos_amplitudes_m,
        "noise_cos_frequencies_hz": stage.noise_cos_frequencies_hz,
    }


def encoder_sizes(arguments: dict[str, Any]) -> dict[str, int]:
    return {
        "noise_sin": min(
            len(arguments["noise_sin_amplitudes_m"]), len(arguments["noise_sin_frequencies_hz"])
        ),
        "noise_cos": min(
            len(arguments["noise_cos_amplitudes_m"]), len(arguments["noise_cos_frequencies_hz"])
        ),
    }


class Encoder:
    """Measured position = true position + noise(t), quantised (ties to even, as
    numpy.round)."""

    __slots__ = ("resolution_m", "noise_m", "measure")

    def __init__(
        self,
        *,
        resolution_m: float,
        noise_sin_amplitudes_m: Sequence[float] = (),
        noise_sin_frequencies_hz: Sequence[float] = (),
        noise_cos_amplitudes_m: Sequence[float] = (),
        noise_cos_frequencies_hz: Sequence[float] = (),
    ):
        self.resolution_m = resolution_m
        arguments: dict[str, Any] = {
            "resolution_m": resolution_m,
            "noise_sin_amplitudes_m": noise_sin_amplitudes_m,
            "noise_sin_frequencies_hz": noise_sin_frequencies_hz,
            "noise_cos_amplitudes_m": noise_cos_amplitudes_m,
            "noise_cos_frequencies_hz": noise_cos_frequencies_hz,
        }
        constants = {**MATH, **encoder_constants(**arguments)}
        sizes = encoder_sizes(arguments)
        self.noise_m = codegen.function(
            "noise", ("t",), [ENCODER_NOISE], "noise", constants=constants, sizes=sizes
        )
        """t_s ↦ the noise added to the true position."""
        self.measure = codegen.function(
            "measure", ("x", "t"), [ENCODER_NOISE, ENCODER], "qm", constants=constants, sizes=sizes
        )
        """(true position, t_s) ↦ the measured position."""
