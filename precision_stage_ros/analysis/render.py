"""Plots of an analysis (matplotlib, an optional extra)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import OutputError
from .frf_result import FrequencyResponse
from .report_text import intervention_lines
from .result import Analysis
from .signals import spans
from .sweep import SweepResult
from .timing import TimingReport
from .verify import Case


def plot_analysis(path: Path, a: Analysis) -> None:
    plt = _pyplot()
    rows = 2 if a.timing is None else 3
    fig, axes = plt.subplots(rows, 2, figsize=(12, 4 * rows))
    ax = axes[0][0]
    ax.plot(a.time_s, 1e6 * a.error_m, lw=0.7, label="measured")
    if a.stage_time_s.size:
        ax.plot(a.stage_time_s, 1e6 * a.stage_true_error_m, lw=0.7, label="true")
    else:
        ax.plot(a.time_s, 1e6 * a.true_error_m, lw=0.7, label="true")
    # Where the controller did not steer: shaded, so a figure never hides it.
    shaded = [
        (spans(a.stage_time_s, a.missed_mask), "tab:red", "missed (0 N applied)"),
        (spans(a.time_s, a.faulted_mask), "tab:orange", "faulted (safe force)"),
    ]
    for runs, colour, label in shaded:
        for i, (t0, t1) in enumerate(runs):
            for axis in (axes[0][0], axes[0][1]):
                axis.axvspan(
                    t0,
                    t1 + 1.0 / a.sample_rate_hz,
                    color=colour,
                    alpha=0.25,
                    lw=0,
                    label=label if i == 0 and axis is ax else None,
                )
    ax.set(xlabel="time (s)", ylabel="tracking error (um)", title="Tracking error")
    ax.legend(loc="upper right")
    ax = axes[0][1]
    ax.plot(a.time_s, a.force_n, lw=0.7)
    ax.set(xlabel="time (s)", ylabel="force (N)", title="Force")
    ax = axes[1][0]
    names = list(a.estimates)
    for i, name in enumerate(names):
        true = a.true_values[name]
        scale = abs(true) if true else 1.0
        (line,) = ax.plot(a.time_s, a.estimate_history[:, i] / scale, lw=0.8, label=name)
        ax.axhline(true / scale, color=line.get_color(), ls="--", lw=0.6)
    ax.set(
        xlabel="time (s)",
        ylabel="estimate / |true| (dashed: true)",
        title="Estimates against true values",
    )
    ax.legend(fontsize=7, loc="upper right")
    ax = axes[1][1]
    ax.semilogx(a.frequency_hz[1:], a.cas_um[1:])
    for ln in a.lines:
        ax.axvline(ln.frequency_hz, ls=":", lw=0.8)
        ax.text(
            ln.frequency_hz,
            0.03,
            f" {ln.label}",
            rotation=90,
            fontsize=7,
            va="bottom",
            transform=ax.get_xaxis_transform(),
        )
    ax.set(
        xlabel="frequency (Hz)",
        ylabel="cumulative amplitude (um)",
        title="Cumulative amplitude spectrum",
    )
    # Live changes, resets and restarts, where they took effect: numbered marks
    # (staggered, as they often come close together) and a list of what they were.
    events = intervention_lines(a.interventions)
    for i, (k, _text) in enumerate(events, start=1):
        t = k / a.sample_rate_hz
        for ax in (axes[0][0], axes[0][1], axes[1][0]):
            ax.axvline(t, color="0.4", ls=":", lw=0.8)
        axes[0][0].text(
            t,
            0.97 - 0.06 * ((i - 1) % 4),
            f" {i}",
            fontsize=7,
            va="top",
            transform=axes[0][0].get_xaxis_transform(),
        )
    if events:
        axes[0][0].text(
            0.99,
            0.03,
            "\n".join(f"{i}: sample {k}: {text}" for i, (k, text) in enumerate(events, start=1)),
            fontsize=7,
            ha="right",
            va="bottom",
            transform=axes[0][0].transAxes,
            bbox={"boxstyle": "round", "fc": "white", "alpha": 0.8},
        )
    if a.timing is not None:
        _plot_timing(axes[2], a.timing, [k for k, _ in events], a.timing.period_us)
    title = f"{a.path.name}: {a.mode}"
    if a.cut_short:
        title += " (cut short: " + "; ".join(a.cut_short)[:120] + ")"
    fig.suptitle(title)
    fig.tight_layout()
    _save(fig, path)


def _plot_timing(axes: Any, timing: TimingReport, events: list[int], period_us: float) -> None:
    """Histograms of each figure (log scales: the tail is the story), and the time
    series of the round trip and the compute with the run's events marked, so the
    worst cases show where they happened (start-up, parameter changes, batches)."""
    import numpy as np

    ax = axes[0]
    edges = np.logspace(-0.5, 4.5, 120)
    for figure in timing.figures.values():
        ax.hist(figure.values_us, bins=edges, histtype="step", label=figure.label)
    ax.axvline(period_us, color="k", ls="--", lw=0.8, label="sample period")
    ax.set(
        xscale="log",
        yscale="log",
        xlabel="time per sample (us)",
        ylabel="samples",
        title="Execution time per sample",
    )
    ax.legend(fontsize=7)
    ax = axes[1]
    for name in ("round_trip_us", "compute_us"):
        series = timing.figures.get(name)
        if series is not None:
            ax.plot(series.sample_index, series.values_us, ",", label=series.label)
    for k in events:
        ax.axvline(k, color="0.4", ls=":", lw=0.8)
    ax.axhline(period_us, color="k", ls="--", lw=0.8)
    ax.set(yscale="log", xlabel="sample", ylabel="us", title="Where the worst cases were")
    ax.legend(fontsize=7, markerscale=20)


def plot_compare(path: Path, analyses: Sequence[Analysis]) -> None:
    plt = _pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(11, 7))
    for a in analyses:
        top.plot(a.time_s, 1e6 * a.error_m, lw=0.7, label=f"{a.path.name} ({a.mode})")
        bottom.semilogx(a.frequency_hz[1:], a.cas_um[1:], label=a.path.name)
    top.set(xlabel="time (s)", ylabel="measured error (um)")
    bottom.set(xlabel="frequency (Hz)", ylabel="cumulative amplitude (um)")
    top.legend(loc="upper right")
    fig.tight_layout()
    _save(fig, path)


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise MissingPlotting() from None
    return plt


def plot_format(path: Path) -> str:
    """The image format ``path`` names by its extension, checked before any work:
    matplotlib would otherwise append ".png" to a name without one (writing
    somewhere else than asked) or fail late on an unknown one."""
    _pyplot()
    from matplotlib.backend_bases import FigureCanvasBase

    supported = FigureCanvasBase.get_supported_filetypes()
    fmt = path.suffix.lstrip(".").lower()
    if not fmt:
        raise OutputError(
            f"plot {str(path)!r} has no extension to name its format (e.g. .png, .pdf, .svg)"
        )
    if fmt not in supported:
        raise OutputError(
            f"plot {str(path)!r}: format {fmt!r} is not supported (one of "
            f"{', '.join(sorted(supported))})"
        )
    return fmt


def _save(fig: Any, path: Path) -> None:
    """Render in memory, then write: a full disk or a vanished directory is an
    OutputError naming the file, never an exit 0 with nothing written."""
    import io

    buffer = io.BytesIO()
    fig.savefig(buffer, dpi=120, format=plot_format(path))
    try:
        with path.open("wb") as handle:
            handle.write(buffer.getvalue())
    except OSError as exc:
        raise OutputError(f"cannot write plot {str(path)!r}: {exc.strerror or exc}") from None


class MissingPlotting(ImportError):
    """matplotlib (the ``plot`` extra) is not installed."""


def _bode_of(gain: Any, phase: Any, r: FrequencyResponse, name: str, label: str) -> None:
    """Measured lines with their ±1σ band (trusted filled, untrusted hollow) over the
    dense model curve."""
    import numpy as np

    f = r.frequencies_hz
    h = r.responses[name]
    sigma = np.minimum(r.spread[name] / np.abs(h), 0.99)
    db = 20 * np.log10(np.abs(h))
    deg = np.degrees(np.angle(h))
    if r.model_dense is not None:
        (curve,) = gain.semilogx(
            r.model_dense["f"], 20 * np.log10(np.abs(r.model_dense[name])), "-", lw=1.0
        )
        color = curve.get_color()
        phase.semilogx(
            r.model_dense["f"], np.degrees(np.angle(r.model_dense[name])), "-", lw=1.0, color=color
        )
    else:
        color = None
    ok = r.trusted
    band = gain.fill_between(
        f,
        db + 20 * np.log10(1 - sigma),
        db + 20 * np.log10(1 + sigma),
        alpha=0.25,
        color=color,
        lw=0,
    )
    color = band.get_facecolor()[0][:3] if color is None else color
    gain.semilogx(f[ok], db[ok], "o", ms=3, color=color, label=f"{label} measured (trusted)")
    gain.semilogx(f[~ok], db[~ok], "o", ms=3, mfc="none", color=color, label=f"{label} untrusted")
    phase.semilogx(f[ok], deg[ok], "o", ms=3, color=color)
    phase.semilogx(f[~ok], deg[~ok], "o", ms=3, mfc="none", color=color)


def plot_frf(path: Path, r: FrequencyResponse, *, limit_db: float | None = None) -> None:
    """Bode of P and L (the model as a dense curve, the lines with their ±1σ band and
    trust), the lines' noise and nonlinear distortion, Nyquist of the dense model
    with the lines and the unit circle, and |S| with its limit."""
    import numpy as np

    plt = _pyplot()
    fig = plt.figure(figsize=(13, 10))
    gain, phase = fig.add_subplot(3, 2, 1), fig.add_subplot(3, 2, 3)
    nyquist, sens = fig.add_subplot(3, 2, 2), fig.add_subplot(3, 2, 4)
    levels = fig.add_subplot(3, 2, 5)
    f = r.frequencies_hz
    _bode_of(gain, phase, r, "L", "L")
    gain.axhline(0.0, color="k", lw=0.6)
    phase.axhline(-180.0, color="k", lw=0.6)
    phase.axhline(180.0, color="k", lw=0.6)
    gain.set(ylabel="|L| (dB)", title=f"loop gain: curve = model ({r.model_label or 'none'})")
    gain.legend(fontsize=7)
    phase.set(xlabel="frequency (Hz)", ylabel="∠L (deg)")
    levels.semilogx(f, 20 * np.log10(np.abs(r.responses["L"])), "k.", ms=3, label="|L|")
    levels.semilogx(
        f, 20 * np.log10(np.abs(r.responses["L"])) + r.noise_db, "b.", ms=3, label="noise"
    )
    if np.isfinite(r.nonlinear_db).any():
        levels.semilogx(
            f,
            20 * np.log10(np.abs(r.responses["L"])) + r.nonlinear_db,
            "r.",
            ms=3,
            label="nonlinear distortion",
        )
    levels.set(xlabel="frequency (Hz)", ylabel="dB", title="the lines' noise and distortion (of L)")
    levels.legend(fontsize=7)
    loop = r.responses["L"]
    if r.model_dense is not None:
        nyquist.plot(r.model_dense["L"].real, r.model_dense["L"].imag, "-", lw=1.0, label="model")
    nyquist.plot(loop.real[r.trusted], loop.imag[r.trusted], "o", ms=3, label="lines (trusted)")
    nyquist.plot(
        loop.real[~r.trusted], loop.imag[~r.trusted], "o", ms=3, mfc="none", label="untrusted"
    )
    circle = np.linspace(0, 2 * np.pi, 200)
    nyquist.plot(np.cos(circle), np.sin(circle), "k:", lw=0.8, label="unit circle")
    nyquist.plot([-1], [0], "r+", ms=12)
    nyquist.set(xlim=(-3, 3), ylim=(-3, 3), aspect="equal", title="Nyquist of L")
    nyquist.legend(loc="upper right", fontsize=7)
    s_db = 20 * np.log10(np.abs(r.responses["S"]))
    if r.model_dense is not None:
        sens.semilogx(
            r.model_dense["f"],
            20 * np.log10(np.abs(r.model_dense["S"])),
            "-",
            lw=1.0,
            label="model",
        )
    sens.semilogx(f[r.trusted], s_db[r.trusted], "o", ms=3, label="lines (trusted)")
    sens.semilogx(f[~r.trusted], s_db[~r.trusted], "o", ms=3, mfc="none", label="untrusted")
    if limit_db is not None:
        sens.axhline(limit_db, color="r", ls="--", lw=0.8, label=f"limit {limit_db:g} dB")
    sens.set(xlabel="frequency (Hz)", ylabel="|S| (dB)", title="input sensitivity")
    sens.legend(fontsize=7)
    from .frf_text import figure_text

    m = r.margins
    fig.suptitle(
        f"{r.path.name}: {r.operating_point.kind}; measured GM {figure_text(m, 'gain_margin_db')}, "
        f"PM {figure_text(m, 'phase_margin_deg')}, |S|max {figure_text(m, 'sensitivity_peak_db')}"
        if not r.instability
        else f"{r.path.name}: no margins: {r.instability}",
        fontsize=9,
    )
    fig.tight_layout()
    _save(fig, path)


def plot_verify(path: Path, cases: Sequence[Case], *, limit_db: float | None = None) -> None:
    """|L| and ∠L (model curves, measured lines) and |S| of every case, and the
    frozen-time margins along the live runs."""
    import numpy as np

    plt = _pyplot()
    fig, axes = plt.subplots(4, 1, figsize=(10, 14))
    gain, phase, sens, track = axes
    for case in cases:
        r = case.response
        f, loop = r.frequencies_hz, r.responses["L"]
        if r.model_dense is not None:
            (curve,) = gain.semilogx(
                r.model_dense["f"], 20 * np.log10(np.abs(r.model_dense["L"])), "-", lw=0.8
            )
            color = curve.get_color()
            phase.semilogx(
                r.model_dense["f"],
                np.degrees(np.angle(r.model_dense["L"])),
                "-",
                lw=0.8,
                color=color,
            )
            sens.semilogx(
                r.model_dense["f"],
                20 * np.log10(np.abs(r.model_dense["S"])),
                "-",
                lw=0.8,
                color=color,
            )
        else:
            color = None
        ok = r.trusted
        gain.semilogx(
            f[ok],
            20 * np.log10(np.abs(loop[ok])),
            ".",
            ms=3,
            color=color,
            label=f"{case.name}: {case.verdict}",
        )
        phase.semilogx(f[ok], np.degrees(np.angle(loop[ok])), ".", ms=3, color=color)
        sens.semilogx(f[ok], 20 * np.log10(np.abs(r.responses["S"][ok])), ".", ms=3, color=color)
        if case.trajectory is not None:
            t = case.trajectory.times_s
            gm = [
                m.gain_margin_db if m.instability is None else np.nan
                for m in case.trajectory.margins
            ]
            pm = [
                m.phase_margin_deg if m.instability is None else np.nan
                for m in case.trajectory.margins
            ]
            track.plot(t, gm, "-", color=color, label=f"{case.name}: GM (dB)")
            track.plot(t, np.array(pm) / 3.0, "--", color=color, label=f"{case.name}: PM/3 (deg)")
    gain.axhline(0.0, color="k", lw=0.6)
    phase.axhline(-180.0, color="k", lw=0.6)
    gain.set(
        ylabel="|L| (dB)",
        title="the loop with adaptation frozen and live (curves: exact model; dots: trusted lines)",
    )
    gain.legend(fontsize=7)
    phase.set(ylabel="∠L (deg)")
    if limit_db is not None:
        sens.axhline(limit_db, color="r", ls="--", lw=0.8)
    sens.set(xlabel="frequency (Hz)", ylabel="|S| (dB)")
    track.set(
        xlabel="time (s)",
        ylabel="margin",
        title="frozen-time margins of the linear part along the live runs",
    )
    track.legend(fontsize=7)
    fig.tight_layout()
    _save(fig, path)


def plot_sweep(path: Path, result: SweepResult) -> None:
    """One varied parameter: the figures against it, both modes; two on a grid: a
    heat map of the RMS error per mode; otherwise (Monte Carlo, or more axes): the
    CDFs of the RMS error and of the adaptive improvement per scenario."""
    import numpy as np

    plt = _pyplot()
    modes = result.modes
    if result.kind == "grid" and len(result.labels) == 1:
        label = result.labels[0]
        x = np.array([p[label] for p in result.points], dtype=float)
        fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
        for ax, metric, unit in zip(
            axes, ("rms_error_um", "peak_error_um", "max_force_n"), ("um", "um", "N")
        ):
            for mode in modes:
                ax.plot(x, result.column(mode, metric), marker="o", ms=3, label=mode)
            ax.set(xlabel=label, ylabel=f"{metric} ({unit})", title=metric)
            ax.legend()
    elif result.kind == "grid" and len(result.labels) == 2:
        a, b = result.labels
        xs = sorted({p[a] for p in result.points})
        ys = sorted({p[b] for p in result.points})
        fig, axes = plt.subplots(1, len(modes), figsize=(6.5 * len(modes), 5), squeeze=False)
        for ax, mode in zip(axes[0], modes):
            grid = np.full((len(ys), len(xs)), np.nan)
            for pair, value in enumerate(result.column(mode, "rms_error_um")):
                point = result.points[pair]
                grid[ys.index(point[b]), xs.index(point[a])] = value
            image = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs], rotation=45, fontsize=7)
            ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys], fontsize=7)
            ax.set(xlabel=a, ylabel=b, title=f"RMS error (um), {mode}")
            fig.colorbar(image, ax=ax)
    else:
        from .sweep import adaptive_improvement

        fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
        ax = axes[0]
        for mode in modes:
            values = np.sort(result.column(mode, "rms_error_um"))
            values = values[np.isfinite(values)]
            ax.step(values, np.arange(1, values.size + 1) / max(values.size, 1), label=mode)
        ax.set(xlabel="RMS error (um)", ylabel="share of scenarios", title="CDF of RMS error")
        ax.legend()
        ax = axes[1]
        improvement = np.sort(adaptive_improvement(result))
        if improvement.size:
            ax.step(improvement, np.arange(1, improvement.size + 1) / improvement.size)
        ax.axvline(0.0, color="k", lw=0.6)
        ax.set(
            xlabel="RMS improvement, adaptive vs fixed (%)",
            ylabel="share of scenarios",
            title="Adaptive improvement per scenario",
        )
    fig.tight_layout()
    _save(fig, path)
