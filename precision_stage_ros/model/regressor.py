"""The Slotine–Li regressor Y, linear in the unknown parameters
(:data:`.equations.REGRESSOR`), so that θᵀY is the model force for
θ = [m, b, k, f_c, a_s,1, a_c,1, …]."""

from __future__ import annotations

from . import codegen
from .codegen import MATH, TWO_PI
from .equations import REGRESSOR


def regressor_size(ripple_harmonics: int) -> int:
    return 4 + 2 * ripple_harmonics


class Regressor:
    __slots__ = ("evaluate",)

    def __init__(
        self,
        *,
        ripple_harmonics: int,
        ripple_pitch_m: float,
        friction_velocity_scale_m_per_s: float,
    ):
        constants: dict[str, object] = {
            **MATH,
            "model_pitch": ripple_pitch_m,
            "model_velocity_scale": friction_velocity_scale_m_per_s,
            **{f"two_pi_j_{j}": TWO_PI * j for j in range(1, ripple_harmonics + 1)},
        }
        sizes = {"harmonics": ripple_harmonics, "estimates": regressor_size(ripple_harmonics)}
        self.evaluate = codegen.function(
            "regressor",
            ("qr_dd", "qr_d", "qm", "vhat"),
            [REGRESSOR],
            f"[{codegen.names('y', sizes['estimates'])}]",
            constants=constants,
            sizes=sizes,
        )
        """(q̈_r, q̇_r, q_m, v̂) ↦ Y as a list."""
