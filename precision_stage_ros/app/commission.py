"""``precision-stage commission``: the lesson's commissioning sequence, offline, in
order, stopping at the first gate that fails (§15: "validate the fixed nominal loop
first, enable adaptation at low gain, inspect estimate trajectories, then expand the
operating envelope gradually").

The gates:

1. **fixed**: the fixed nominal loop (θ₀) is stable, with the margins (the exact model's,
   ``analysis/margins.py``), and passes the spec's ``fixed:`` criteria when it has them
   (the benchmark's fixed loop is meant to miss the adaptive targets).
2. **low-gain**: adaptation at Γ × ``--low-gain-scale`` runs without a fault or a
   saturated sample, and the frozen-time margins along its θ̂(t) stay within the limits.
3. **estimates**: in that run, which estimates are identified (``analysis/
   identifiability.py``); none ends at a projection bound, and none whose direction the
   data hardly excite (under 1 % of its own excitation) drifts (moves by more than 5 % of
   its bounds' range).
4. **full-gain**: adaptation at the configured Γ passes the spec, with the margins.
5. **envelope**: the spec holds at every corner of ±p on each ``--widen`` parameter, for
   p in ``--steps`` stages (5 %, 10 %, 20 %, … doubling), each stage before the next.

Every run is an MCAP log in ``--out``, read back by ``analyze`` (one truth for the
figures), and each gate says the command that reproduces it. One report: ``report.md``
and ``report.json``; exit 0 only when every gate run passes.
"""

from __future__ import annotations

import argparse
import itertools
import math
import shlex
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..params.config import Scenario, load_scenario
from ..params.modes import ControlMode

GATES = ("fixed", "low-gain", "estimates", "full-gain", "envelope")
DRIFT_SHARE = 0.05
UNEXCITED_SHARE = 0.01
DEFAULT_WIDEN = ("stage.mass_kg", "stage.coulomb_friction_n")


@dataclass
class Gate:
    name: str
    passed: bool | None = None
    """None: not run (a gate before it failed, or not asked for)."""
    reasons: list[str] = field(default_factory=list)
    figures: dict[str, Any] = field(default_factory=dict)
    commands: list[str] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def verdict(self) -> str:
        return "not run" if self.passed is None else ("PASS" if self.passed else "FAIL")


@dataclass
class CommissionSpec:
    spec: Any  # analysis.acceptance.Spec
    fixed: Any | None
    margins: Any  # analysis.verify.Limits


def read_commission_spec(path: Path) -> CommissionSpec:
    """An acceptance file (``check``'s), with two optional sections: ``fixed:`` (its
    own ``limits:`` for the fixed loop) and ``margins:`` (verify's limits)."""
    import yaml

    from ..analysis.acceptance import spec_from_mapping
    from ..analysis.verify import Limits
    from ..params.config import UniqueKeyLoader

    where = f"acceptance file {str(path)!r}"
    try:
        document = yaml.load(path.read_text(encoding="utf-8"), Loader=UniqueKeyLoader)
    except FileNotFoundError:
        raise ConfigError(f"{where} does not exist") from None
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ConfigError(f"{where}: {exc}") from None
    if not isinstance(document, dict):
        raise ConfigError(f"{where} is not a mapping")
    fixed_part = document.pop("fixed", None)
    margins_part = document.pop("margins", None) or {}
    spec = spec_from_mapping(document, where=where)
    fixed = None
    if fixed_part is not None:
        if not isinstance(fixed_part, dict) or set(fixed_part) - {"limits"}:
            raise ConfigError(f"{where}: fixed: holds only limits:")
        options = {k: v for k, v in document.items() if k != "limits"}
        fixed = spec_from_mapping({**options, **fixed_part}, where=f"{where}, fixed:")
    if not isinstance(margins_part, dict):
        raise ConfigError(f"{where}: margins: is not a mapping")
    known = {"min_gain_margin_db", "min_phase_margin_deg", "max_sensitivity_peak_db"}
    unknown = set(margins_part) - known
    if unknown:
        raise ConfigError(f"{where}: margins: unknown limit {sorted(unknown)[0]!r}")
    margins = Limits(**{k: float(v) for k, v in margins_part.items()})
    return CommissionSpec(spec, fixed, margins)


class Commissioning:
    def __init__(self, args: argparse.Namespace, scenario: Scenario, spec: CommissionSpec):
        self.args, self.scenario, self.spec = args, scenario, spec
        self.out = Path(args.out)
        self.base_command = ["precision-stage", "simulate"] + (
            ["--params-file", args.params_file] if args.params_file else []
        )
        self.low_run: Any = None  # the low-gain run's analysis, for gate 3
        self.plots: list[str] = []

    # -- runs -------------------------------------------------------------

    def run(
        self,
        name: str,
        scenario: Scenario,
        sets: Sequence[str],
        spec: Any | None,
        *,
        plot: bool = True,
    ) -> tuple[Any, list[Any], list[str]]:
        """Simulate, write the log, analyze it (and judge it): the analysis, the verdicts
        and the commands that reproduce it."""
        from ..analysis.acceptance import judge
        from ..analysis.report import analyze
        from ..evaluate.simulation import simulate
        from ..io.offline_log import write_simulation_log

        log = self.out / f"{name}.mcap"
        trace = simulate(scenario.stage, scenario.controller, record_estimates=True)
        write_simulation_log(log, scenario, trace, overwrite=True)
        options = spec.options if spec is not None else None
        window = options.window_start_s if options is not None else None
        result = analyze(
            log,
            options=options,
            arrays=True,
            **({} if window is None else {"settling_time_s": window}),
        )
        verdicts = judge(spec, result.figures) if spec is not None else []
        words = [*self.base_command, "--mode", scenario.controller.mode.value]
        for item in sets:
            words += ["--set", item]
        commands = [shlex.join([*words, "--mcap", str(log), "--overwrite"])]
        if plot:
            self.plot(log, result)
        if spec is not None:
            commands.append(
                shlex.join(["precision-stage", "check", str(log), "--spec", str(self.args.spec)])
            )
        return result, verdicts, commands

    def plot(self, log: Path, result: Any) -> None:
        """The run's analyze figure (the estimate trajectories among it), beside its log;
        without matplotlib, none (the report says what it has)."""
        from ..analysis.render import MissingPlotting, plot_analysis

        try:
            plot_analysis(log.with_suffix(".png"), result)
        except MissingPlotting:
            return
        self.plots.append(log.with_suffix(".png").name)

    def margins_of(self, estimates: Sequence[float]) -> Any:
        from ..analysis import linear_model
        from ..analysis.margins import RationalLoop, exact_margins

        return exact_margins(RationalLoop.of(linear_model.loop(self.scenario, tuple(estimates))))

    def margin_failures(self, m: Any, where: str) -> list[str]:
        return list(self.spec.margins.failures(m, where))

    def trajectory_failures(self, result: Any, gate: Gate) -> None:
        """The exact frozen-time margins at 20 θ̂(t) along a run."""
        import numpy as np

        history = result.estimate_history
        rows = [
            history[k] for k in np.unique(np.linspace(0, len(history) - 1, 20).round().astype(int))
        ]
        worst: dict[str, float] = {}
        for row in rows:
            if not np.all(np.isfinite(row)):
                continue
            m = self.margins_of(row)
            problems = self.margin_failures(m, "frozen-time model along the run")
            if problems:
                gate.reasons += problems[:1]
                gate.passed = False
                return
            for name in ("gain_margin_db", "phase_margin_deg"):
                worst[name] = min(worst.get(name, math.inf), getattr(m, name))
            worst["sensitivity_peak_db"] = max(
                worst.get("sensitivity_peak_db", -math.inf), m.sensitivity_peak_db
            )
        gate.figures["frozen_time_worst"] = worst

    @staticmethod
    def run_failures(result: Any, verdicts: Sequence[Any], gate: Gate) -> None:
        figures = {
            "true_rms_error_um": result.true_rms_error_um,
            "true_peak_error_um": result.true_peak_error_um,
            "max_force_n": result.max_force_n,
            "saturated_samples": result.saturated_samples,
            "faulted_samples": result.faulted_samples,
        }
        gate.figures.update(figures)
        gate.figures["criteria"] = [
            {"metric": v.metric, "value": v.value, "limit": v.limit, "passed": v.passed}
            for v in verdicts
        ]
        for v in verdicts:
            if not v.passed:
                gate.reasons.append(f"{v.metric} {v.value:.6g} > {v.limit:g}")

    # -- gates ------------------------------------------------------------

    def gate_fixed(self, gate: Gate) -> None:
        ctrl = self.scenario.controller
        m = self.margins_of(ctrl.initial_estimates)
        gate.figures["margins"] = m.as_dict()
        gate.reasons += self.margin_failures(m, "the fixed loop's exact model")
        fixed = self.scenario.with_mode(ControlMode.FIXED)
        result, verdicts, commands = self.run("1-fixed", fixed, [], self.spec.fixed)
        gate.commands += commands
        self.run_failures(result, verdicts, gate)
        if self.spec.fixed is None:
            gate.figures["note"] = (
                "the spec has no fixed: section: the fixed loop is judged on its margins"
            )
        gate.passed = not gate.reasons

    def gate_low_gain(self, gate: Gate) -> None:
        scale = self.scenario.controller.adaptation_gain_scale * self.args.low_gain_scale
        low = self.adaptive(adaptation_gain_scale=scale)
        result, _verdicts, commands = self.run(
            "2-low-gain", low, [f"controller.adaptation_gain_scale={scale:g}"], None
        )
        gate.commands += commands
        self.run_failures(result, [], gate)
        if result.faulted_samples:
            gate.reasons.append(f"{result.faulted_samples} faulted samples")
        if result.saturated_samples:
            gate.reasons.append(f"{result.saturated_samples} saturated samples")
        self.trajectory_failures(result, gate)
        self.low_run = result
        gate.passed = not gate.reasons

    def gate_estimates(self, gate: Gate) -> None:
        result = self.low_run
        if result is None:
            low = self.adaptive(
                adaptation_gain_scale=self.scenario.controller.adaptation_gain_scale
                * self.args.low_gain_scale
            )
            result, _v, commands = self.run("2-low-gain", low, [], None)
            gate.commands += commands
        gate.commands.append(
            shlex.join(["precision-stage", "analyze", str(self.out / "2-low-gain.mcap")])
        )
        ctrl = self.scenario.controller
        ident = result.identifiability
        verdicts = {e.name: e for e in ident.estimates} if ident is not None else {}
        gate.figures["identifiability"] = None if ident is None else ident.as_dict()
        history = result.estimate_history
        for i, name in enumerate(ctrl.estimate_names):
            if name in result.pinned:
                gate.reasons.append(
                    f"{name} ends at a projection bound ({result.estimates[name]:.6g})"
                )
            span = ctrl.upper_bounds[i] - ctrl.lower_bounds[i]
            moved = abs(float(history[-1, i]) - float(history[0, i])) if len(history) else 0.0
            verdict = verdicts.get(name)
            # Drift: it moved, though the data hardly excite its direction (a share of
            # under 1 %: what moves it is noise, or another estimate's error). A slow
            # estimate with a direction of its own (low gain) is converging, not drifting.
            if (
                verdict is not None
                and verdict.share < UNEXCITED_SHARE
                and moved > DRIFT_SHARE * span
            ):
                gate.reasons.append(
                    f"{name} moved by {moved:.4g} ({100 * moved / span:.1f} % of its bounds' "
                    f"range) though its direction got {100 * verdict.share:.2f} % of its "
                    "excitation: drift, not identification"
                )
        gate.figures["not_identified"] = [
            n for n, v in verdicts.items() if v.verdict == "not identified"
        ]
        gate.passed = not gate.reasons

    def gate_full_gain(self, gate: Gate) -> None:
        full = self.adaptive()
        result, verdicts, commands = self.run("4-full-gain", full, [], self.spec.spec)
        gate.commands += commands
        self.run_failures(result, verdicts, gate)
        self.trajectory_failures(result, gate)
        gate.passed = not gate.reasons

    def gate_envelope(self, gate: Gate) -> None:
        from ..params.sweep import apply_point, parse_target

        targets = {label: parse_target(label) for label in self.args.widen}
        stages = [0.05 * 2**i for i in range(self.args.steps)]
        gate.figures["stages"] = []
        for share in stages:
            corners = list(itertools.product((-1.0, 1.0), repeat=len(targets)))
            failed = []
            for corner in corners:
                point = {}
                for (label, target), sign in zip(targets.items(), corner):
                    node = getattr(self.scenario, target.node)
                    value = getattr(node, target.name)
                    if target.index is not None:
                        value = value[target.index]
                    point[label] = float(value) * (1.0 + sign * share)
                scenario = apply_point(self.scenario, point, targets).with_mode(
                    ControlMode.ADAPTIVE
                )
                sets = [f"{k}={v!r}" for k, v in point.items()]
                name = f"5-envelope-{round(100 * share)}pct-" + "".join(
                    "+" if s > 0 else "-" for s in corner
                )
                result, verdicts, commands = self.run(
                    name, scenario, sets, self.spec.spec, plot=False
                )
                bad = [v for v in verdicts if not v.passed]
                if bad:
                    failed.append((point, bad, commands))
                elif not failed:
                    gate.commands += commands[:1]
            gate.figures["stages"].append(
                {"share": share, "corners": len(corners), "failed": len(failed)}
            )
            if failed:
                point, bad, commands = failed[0]
                shown = ", ".join(f"{k}={v:.6g}" for k, v in point.items())
                gate.reasons.append(
                    f"at ±{100 * share:g} %: {len(failed)} of {len(corners)} corners fail, "
                    f"first {shown}: "
                    + "; ".join(f"{v.metric} {v.value:.6g} > {v.limit:g}" for v in bad)
                )
                gate.commands += commands
                break
        gate.passed = not gate.reasons

    def adaptive(self, **changes: Any) -> Scenario:
        ctrl = replace(self.scenario.controller, mode=ControlMode.ADAPTIVE, **changes)
        return replace(self.scenario, controller=ctrl)


def commission(args: argparse.Namespace) -> tuple[list[Gate], float]:
    from ..model.conditioning import check_reference
    from ..params.config import parse_overrides

    asked = _gates(args.gates)
    if args.steps < 1:
        raise ConfigError(f"--steps: value {args.steps} must be at least 1")
    if not 0.0 < args.low_gain_scale < 1.0:
        raise ConfigError(f"--low-gain-scale: value {args.low_gain_scale!r} is not in (0, 1)")
    from ..params.sweep import parse_target

    for label in args.widen:
        parse_target(label)  # ConfigError names a bad one
    scenario = load_scenario(args.params_file, overrides=parse_overrides(args.set))
    check_reference(scenario.stage, scenario.controller)
    spec = read_commission_spec(Path(args.spec))
    out = Path(args.out)
    if (out / "report.json").exists() and not args.overwrite:
        raise ConfigError(
            f"--out: {str(out)!r} holds a report already; give another directory, or pass "
            "--overwrite to replace it"
        )
    out.mkdir(parents=True, exist_ok=True)
    work = Commissioning(args, scenario, spec)
    steps: dict[str, Callable[[Gate], None]] = {
        "fixed": work.gate_fixed,
        "low-gain": work.gate_low_gain,
        "estimates": work.gate_estimates,
        "full-gain": work.gate_full_gain,
        "envelope": work.gate_envelope,
    }
    gates = [Gate(name) for name in GATES]
    started = time.monotonic()
    for gate in gates:
        if gate.name not in asked:
            continue
        t0 = time.monotonic()
        work.plots = []
        steps[gate.name](gate)
        if work.plots and gate.name != "envelope":
            gate.figures["plots"] = list(work.plots)
        gate.seconds = time.monotonic() - t0
        if not gate.passed:
            break
    return gates, time.monotonic() - started


def _gates(text: str | None) -> list[str]:
    if not text:
        return list(GATES)
    names = [n.strip() for n in text.split(",") if n.strip()]
    for name in names:
        if name not in GATES:
            raise ConfigError(f"--gates: unknown gate {name!r} (one of {', '.join(GATES)})")
    return names
