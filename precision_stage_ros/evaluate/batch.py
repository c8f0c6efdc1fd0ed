"""Many scenarios of one structure in one pass: the closed loop over a batch.

A sweep runs thousands of scenarios that differ only in their values (mass,
friction, gains…). The loop's text depends only on the structure (sizes and the
features that are on, :func:`.loop.closed_loop_text`), so this module writes that
text once more, inside a loop over the batch's scenarios, with every scalar symbol
read from the scenario's row of a parameter matrix, and compiles it with numba
when numba is installed (the ``batch`` extra). It is the same statements as
``simulate``'s loop, in the same order, over the same C library's ``sin``,
``cos`` and ``tanh``: each scenario's figures equal its own ``simulate``'s
(``test/evaluate/test_batch.py`` checks 60 random scenarios, saturating ones
among them). The loop runs two scenarios side by side (:mod:`.lanes`), each on
its own renamed symbols: the same statements again.

What the fast path cannot do it leaves to ``simulate``: a scenario whose sample
needs the safety supervisor (a non-finite or implausible sample, a law with no
finite force) is marked, and :func:`simulate_batch` runs it through
:func:`.simulation.simulate`, which runs the objects the nodes run. Without
numba every scenario is run that way: the same results, one scenario at a time.

The kernel keeps per sample what the acceptance figures are computed from: the
measured error, the force, the saturation flag, the measured position, and the true
position and the reference (the true error, which the criteria judge); and the final
estimates.
"""

from __future__ import annotations

import functools
import math
import sys
from collections.abc import Callable, Collection, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import DivergedError
from ..model import codegen
from ..params.values import ControllerParams, StageParams, check_consistent
from .lanes import paired_loop
from .loop import closed_loop_text
from .shared_terms import SharedTerms, shared_terms
from .simulation import simulate, true_errors

if TYPE_CHECKING:
    import numpy as np

RECORD = [
    "e_out[n, k] = e; u_out[n, k] = u; sat_out[n, k] = saturated; q_out[n, k] = qm",
    "x_out[n, k] = x; qd_out[n, k] = qd",
]
BAIL = ["status[n] = k + 1", "break"]


@dataclass(frozen=True)
class Structure:
    """What one compiled kernel serves: the loop's text and its fixed symbols."""

    source: str
    """The kernel's text (``def run_batch``)."""
    columns: tuple[str, ...]
    """The per-scenario symbols, in the parameter matrix's column order."""
    fixed: tuple[tuple[str, Any], ...]
    """The symbols every scenario of the batch must share (ints, tables)."""
    samples: int
    estimates: int
    terms: int = 0
    """The shared terms' table's columns (:mod:`.shared_terms`; 0: no table)."""
    block: int = 0
    """The table's rows when it is filled a block at a time (0: one row a sample)."""

    @property
    def table_rows(self) -> int:
        """The rows of the table the kernel is passed."""
        return self.block or self.samples


TABLE_BYTES = 64 << 20
"""The largest table of shared terms a batch makes whole (64 MB: 20 000 samples of the
benchmark's 6 terms take 1 MB; a 10-minute run at 10 kHz would take 288 MB). A longer
scenario's table is filled a block of :data:`TABLE_BLOCK` samples at a time, by each
pair of lanes as it reaches the block: the terms computed once per two scenarios, not
once per batch, in 196 kB."""
TABLE_BLOCK = 4096
"""A block's samples (a power of two: sample k's row is ``k & 4095``)."""


def _per_scenario(value: object) -> bool:
    return isinstance(value, (float, bool))


def structure_of(
    stage: StageParams, ctrl: ControllerParams, shared: Collection[str] = ()
) -> tuple[Structure, list[float]]:
    """The scenario's :class:`Structure` and its row of the parameter matrix.
    ``shared``: the columns every scenario of the batch has the same value in; the
    terms they alone decide are computed once per batch (:mod:`.shared_terms`)."""
    text = closed_loop_text(stage, ctrl, bail=BAIL, record=RECORD)
    constants = text.constants
    columns = tuple(sorted(k for k, v in constants.items() if _per_scenario(v)))
    fixed = tuple(
        sorted((k, v) for k, v in constants.items() if not _per_scenario(v) and not callable(v))
    )
    flags = frozenset(name for name in columns if isinstance(constants[name], bool))
    structure = _structure(
        (tuple(text.start), tuple(text.sample), text.theta),
        columns,
        flags,
        fixed,
        frozenset(shared),
        stage.samples,
        len(ctrl.initial_estimates),
        (TABLE_BYTES, TABLE_BLOCK),  # read here, so that the cache key holds them
    )
    return structure, [float(constants[name]) for name in columns]  # type: ignore[arg-type]


@functools.lru_cache(maxsize=64)
def _structure(
    text: tuple[tuple[str, ...], tuple[str, ...], str],
    columns: tuple[str, ...],
    flags: frozenset[str],
    fixed: tuple[tuple[str, Any], ...],
    shared: frozenset[str],
    samples: int,
    estimates: int,
    table: tuple[int, int],
) -> Structure:
    """The kernel of a structure (cached: a sweep asks for it per scenario, and writing
    it out cost a third of a millisecond a scenario, measured 2026-12-22)."""
    start, sample, theta = text
    table_bytes, table_block = table

    def loads(names: Collection[str], row: str = "n") -> list[str]:
        return [
            f"{name} = P[{row}, {i}] != 0.0" if name in flags else f"{name} = P[{row}, {i}]"
            for i, name in enumerate(columns)
            if name in names
        ]

    known = shared | {name for name, _ in fixed}
    terms = shared_terms(start, sample, known) if shared else SharedTerms(sample, (), 0)
    block = 0
    if terms.terms and samples * terms.terms * 8 > table_bytes:
        if table_block <= 0 or table_block & (table_block - 1):
            raise ValueError(f"the table's block of {table_block} samples is not a power of 2")
        block = table_block
        terms = shared_terms(start, sample, known, f"k & {block - 1}")
    per_scenario = [*loads(columns), *start, "status[n] = 0"]
    final = [f"final = ({theta},)", f"for i in range({estimates}):", "    est_out[n, i] = final[i]"]
    head = "def run_batch(P, TAB, e_out, u_out, sat_out, q_out, x_out, qd_out, est_out, status):"
    if not terms.terms:
        lines = [head, *paired_loop(per_scenario, terms.sample, final)]
    elif not block:
        lines = [
            head,
            "    if P.shape[0] > 0:  # the shared terms, from the first row (all rows agree)",
            "        n = 0",
            *codegen.indent(loads(shared), 2),
            "        for k in range(samples):",
            *codegen.indent(list(terms.table), 3),
            # Two scenarios at a time (lanes.py: the same statements, 1.3 times the speed).
            *paired_loop(per_scenario, terms.sample, final),
        ]
    else:
        # The pair fills the next block as it reaches it, from its first row's shared
        # columns (every row agrees), with the very statements a whole table's fill runs
        # on sample kt: the same doubles, so every row keeps its bits.
        fill = [
            f"if k & {block - 1} == 0:",
            f"    for kt in range(k, min(k + {block}, samples)):",
            *codegen.indent(codegen.renamed(terms.table, {"k": "kt"}), 2),
        ]
        pair = paired_loop(
            per_scenario, terms.sample, final, per_pair=loads(shared, "n0"), each_sample=fill
        )
        lines = [head, *pair]
    return Structure(
        source="\n".join(lines) + "\n",
        columns=columns,
        fixed=fixed,
        samples=samples,
        estimates=estimates,
        terms=terms.terms,
        block=block,
    )


@dataclass(frozen=True)
class BatchResult:
    """One scenario's per-sample columns (numpy) and final estimates."""

    error_m: np.ndarray
    force_n: np.ndarray
    saturated: np.ndarray
    measured_m: np.ndarray
    true_error_m: np.ndarray
    """x_k − q_d(t_k): the stage's truth (every sample, as ``analyze``'s)."""
    final_estimates: tuple[float, ...]
    supervised: bool
    """Run by ``simulate`` (the supervisor's path, or no numba)."""
    diverged: bool = False
    """The run left the floating-point range (``simulate``'s DivergedError): the loop is
    unstable there, and the columns are NaN."""


_KERNELS: dict[Structure, Callable[..., Any]] = {}


def numba_available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


@functools.lru_cache(maxsize=1)
def _round_half_even() -> Callable[[float], float]:
    import numba
    import numpy as np

    # Python's round(v) is an int, but the encoder multiplies it by the resolution
    # at once: the float np.rint gives (ties to even too) makes the same product
    # (the int came from a float, so it converts back exactly); and it does not
    # overflow where round() would raise: the non-finite q_m is then the bail-out.
    @numba.njit(cache=False)
    def rint(value: float) -> float:
        return np.rint(value)  # type: ignore[no-any-return]

    return rint  # type: ignore[no-any-return]


def kernel(structure: Structure) -> Callable[..., Any]:
    """The compiled ``run_batch`` of a structure: from numba's cache on disk when it is
    there (:mod:`.kernel_cache`), compiled and kept there when not, compiled in memory
    when the cache cannot be used; once per process."""
    compiled = _KERNELS.get(structure)
    if compiled is None:
        compiled = _cached_kernel(structure) or _memory_kernel(structure)
        _KERNELS[structure] = compiled
    return compiled


_FILES: dict[Structure, Path | None] = {}


def kernel_file(structure: Structure) -> Path | None:
    """The kernel's module in the cache, written if it is not there (None: the cache
    cannot be used, and the reason has been warned of once); once per process (the
    sweep asks before it compiles, and again to compile)."""
    if structure not in _FILES:
        _FILES[structure] = _written(structure)
    return _FILES[structure]


def _written(structure: Structure) -> Path | None:
    from . import kernel_cache

    try:
        fixed = [(name, _frozen(value)) for name, value in structure.fixed]
        return kernel_cache.written(kernel_cache.module_text(structure.source, fixed))
    except (OSError, TypeError) as exc:
        _warn_once(
            f"warning: the batch kernel cache {str(kernel_cache.cache_directory())!r} cannot "
            f"be used ({exc}); compiling in memory (set {kernel_cache.CACHE_VARIABLE})"
        )
        return None


def needs_compile(structure: Structure) -> bool:
    """Whether :func:`kernel` will compile (no entry of numba's for it, or no cache)."""
    from . import kernel_cache

    if structure in _KERNELS:
        return False
    path = kernel_file(structure)
    return path is None or not kernel_cache.cached(path)


def _cached_kernel(structure: Structure) -> Callable[..., Any] | None:
    from . import kernel_cache

    path = kernel_file(structure)
    if path is None:
        return None
    for attempt in range(2):
        try:
            run = kernel_cache.imported(path)
            _warm_up(run, structure)
            return run
        except Exception as exc:  # numba raises on an entry of its cache that is damaged
            for entry in kernel_cache.numba_entries(path):
                entry.unlink(missing_ok=True)
            if attempt:
                _warn_once(
                    f"warning: the cached batch kernel {str(path)!r} does not load ({exc}); "
                    "compiling in memory"
                )
    return None


def _memory_kernel(structure: Structure) -> Callable[..., Any]:
    import numba

    namespace: dict[str, object] = {
        "sin": math.sin,
        "cos": math.cos,
        "tanh": math.tanh,
        "isfinite": math.isfinite,
        "round": _round_half_even(),
        **{name: _frozen(value) for name, value in structure.fixed},
    }
    python = codegen.compile_function("run_batch", structure.source.splitlines(), namespace)
    compiled: Callable[..., Any] = numba.njit(cache=False, nogil=True)(python)
    return compiled


def _warm_up(run: Callable[..., Any], structure: Structure) -> None:
    """Compile (or load) ``run`` for the array types :func:`simulate_batch` passes, on
    a batch of no scenarios."""
    import numpy as np

    samples = structure.samples
    empty = [np.zeros((0, samples)) for _ in range(5)]
    run(
        np.zeros((0, len(structure.columns))),
        np.zeros((structure.table_rows, structure.terms)),
        empty[0],
        empty[1],
        np.zeros((0, samples), dtype=np.bool_),
        empty[2],
        empty[3],
        empty[4],
        np.zeros((0, structure.estimates)),
        np.zeros(0, dtype=np.int64),
    )


_WARNED: set[str] = set()


def _warn_once(message: str) -> None:
    if message not in _WARNED:
        _WARNED.add(message)
        print(message, file=sys.stderr)


def _frozen(value: object) -> object:
    # A long table (the excitation's period) is an array to numba; a short tuple
    # (the delay line's zeros) stays a tuple, which the delay line concatenates.
    if isinstance(value, (tuple, list)) and len(value) > 32:
        import numpy as np

        return np.asarray(value, dtype=float)
    return value


def _group(
    scenarios: Sequence[tuple[StageParams, ControllerParams]], shared: Collection[str] | None
) -> Iterator[tuple[Structure, list[int], list[list[float]]]]:
    """The scenarios by structure; each group's kernel computes the terms of the columns
    its rows agree on (and ``shared`` allows: None, any) once for the group."""
    import numpy as np

    groups: dict[Structure, tuple[list[int], list[list[float]]]] = {}
    for index, (stage, ctrl) in enumerate(scenarios):
        check_consistent(stage, ctrl)
        structure, row = structure_of(stage, ctrl)
        members, rows = groups.setdefault(structure, ([], []))
        members.append(index)
        rows.append(row)
    for structure, (members, rows) in groups.items():
        agree = _agreeing(structure.columns, np.array(rows, dtype=float))
        if shared is not None:
            agree &= set(shared)
        if agree:
            structure, _ = structure_of(*scenarios[members[0]], shared=agree)
        yield structure, members, rows


def kernel_structures(
    scenarios: Sequence[tuple[StageParams, ControllerParams]], shared: Collection[str] | None
) -> list[Structure]:
    """The structures whose kernels :func:`simulate_batch` runs for this batch."""
    return [structure for structure, _, _ in _group(scenarios, shared)]


def _agreeing(columns: Sequence[str], rows: np.ndarray) -> set[str]:
    """The columns with one value in every row (a NaN agrees with nothing)."""
    same = (rows == rows[:1]).all(axis=0)
    return {name for name, agrees in zip(columns, same.tolist()) if agrees}


def shared_columns(scenarios: Sequence[tuple[StageParams, ControllerParams]]) -> frozenset[str]:
    """The columns these scenarios agree on, structure by structure: what a sweep gives
    every chunk's :func:`simulate_batch` (``shared``), so that its chunks, small or
    large, run one kernel (a chunk of one scenario agrees on every column)."""
    import numpy as np

    by_structure: dict[Structure, list[list[float]]] = {}
    for stage, ctrl in scenarios:
        structure, row = structure_of(stage, ctrl)
        by_structure.setdefault(structure, []).append(row)
    out: set[str] = set()
    for structure, rows in by_structure.items():
        out |= _agreeing(structure.columns, np.array(rows, dtype=float))
    return frozenset(out)


def simulate_batch(
    scenarios: Sequence[tuple[StageParams, ControllerParams]],
    *,
    use_numba: bool | None = None,
    shared: Collection[str] | None = None,
) -> list[BatchResult]:
    """Each scenario's run, in the order given (see the module's text). ``shared``
    (see :func:`shared_columns`): the columns whose terms may be computed once for the
    batch, where its rows agree on them; None: wherever they agree."""
    import numpy as np

    if use_numba is None:
        use_numba = numba_available()
    results: list[BatchResult | None] = [None] * len(scenarios)
    if use_numba:
        for structure, members, rows in _group(scenarios, shared):
            count, samples = len(members), structure.samples
            e_out = np.zeros((count, samples))
            u_out = np.zeros((count, samples))
            sat_out = np.zeros((count, samples), dtype=np.bool_)
            q_out = np.zeros((count, samples))
            x_out = np.zeros((count, samples))
            qd_out = np.zeros((count, samples))
            est_out = np.zeros((count, structure.estimates))
            status = np.zeros(count, dtype=np.int64)
            kernel(structure)(
                np.array(rows, dtype=float),
                np.zeros((structure.table_rows, structure.terms)),
                e_out,
                u_out,
                sat_out,
                q_out,
                x_out,
                qd_out,
                est_out,
                status,
            )
            for j, index in enumerate(members):
                if status[j] == 0:
                    results[index] = BatchResult(
                        error_m=e_out[j],
                        force_n=u_out[j],
                        saturated=sat_out[j],
                        measured_m=q_out[j],
                        # A run the kernel finished needed no supervisor: it has a
                        # reference at every sample.
                        true_error_m=x_out[j] - qd_out[j],
                        final_estimates=tuple(float(v) for v in est_out[j]),
                        supervised=False,
                    )
    for index, result in enumerate(results):
        if result is None:
            stage, ctrl = scenarios[index]
            try:
                trace = simulate(stage, ctrl)
            except DivergedError:
                # A row of its own, marked, never the sweep's end (issue 25, R2).
                nan = np.full(stage.samples, math.nan)
                results[index] = BatchResult(
                    error_m=nan,
                    force_n=nan,
                    saturated=np.zeros(stage.samples, dtype=bool),
                    measured_m=nan,
                    true_error_m=nan,
                    final_estimates=(math.nan,) * len(ctrl.initial_estimates),
                    supervised=True,
                    diverged=True,
                )
                continue
            results[index] = BatchResult(
                error_m=np.array(trace.error_m),
                force_n=np.array(trace.force_n),
                saturated=np.array(trace.saturated),
                measured_m=np.array(trace.measured_position_m),
                true_error_m=np.array(true_errors(trace, ctrl)),
                final_estimates=trace.final_estimates,
                supervised=True,
            )
    return [r for r in results if r is not None]


def sample_times(stage: StageParams) -> np.ndarray:
    """t_k = k·dt as the loop computes it (an int times dt, exactly)."""
    import numpy as np

    return np.arange(stage.samples, dtype=float) * stage.dt_s
