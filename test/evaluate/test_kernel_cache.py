"""The batch kernels on disk (evaluate/kernel_cache.py): a second process compiles
nothing and gets the same rows to the bit; a damaged module or a damaged numba entry is
rebuilt, never trusted; a cache that cannot be written falls back to compiling in
memory with a one-line warning."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

PROBE = r"""
import dataclasses, json, sys
from precision_stage_ros.params.config import load_scenario
from precision_stage_ros.evaluate import batch
scenario = load_scenario(overrides={"stage": {"duration_s": 0.2}})
runs = [(dataclasses.replace(scenario.stage, mass_kg=0.5 + 0.05 * i), scenario.controller)
        for i in range(3)]
(structure,) = batch.kernel_structures(runs, None)
compile_due = batch.needs_compile(structure)
results = batch.simulate_batch(runs)
stats = getattr(batch.kernel(structure), "stats", None)
print(json.dumps({
    "compile_due": compile_due,
    "hits": sum(stats.cache_hits.values()) if stats else 0,
    "misses": sum(stats.cache_misses.values()) if stats else 0,
    "rows": [[list(map(float.hex, map(float, r.error_m))), list(map(float.hex, r.final_estimates))]
             for r in results],
    "supervised": [r.supervised for r in results],
}))
"""


def probe(cache: Path) -> tuple[dict, str]:
    done = subprocess.run(
        [sys.executable, "-c", PROBE],
        env={**os.environ, "PRECISION_STAGE_CACHE": str(cache)},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout), done.stderr


def in_memory_rows() -> list:
    """The same runs through the kernel compiled in memory, as before the cache."""
    import dataclasses

    from precision_stage_ros.evaluate import batch
    from precision_stage_ros.params.config import load_scenario

    scenario = load_scenario(overrides={"stage": {"duration_s": 0.2}})
    runs = [
        (dataclasses.replace(scenario.stage, mass_kg=0.5 + 0.05 * i), scenario.controller)
        for i in range(3)
    ]
    (structure,) = batch.kernel_structures(runs, None)
    memory = batch._memory_kernel(structure)
    batch._KERNELS[structure] = memory
    try:
        results = batch.simulate_batch(runs)
    finally:
        del batch._KERNELS[structure]
    return [
        [list(map(float.hex, map(float, r.error_m))), list(map(float.hex, r.final_estimates))]
        for r in results
    ]


# A cold compile costs 5-7 s of a worker (the paired-lanes kernel; 2026-12-22), so the
# module compiles into one cache once, and each test damages a copy of it: copytree
# keeps the files' mtimes, which numba's index checks against the module's.
@pytest.fixture(scope="module")
def cold(tmp_path_factory) -> tuple[Path, dict]:
    cache = tmp_path_factory.mktemp("cold-cache")
    result, _ = probe(cache)
    return cache, result


@pytest.fixture(scope="module")
def memory_rows() -> list:
    return in_memory_rows()


@pytest.fixture
def filled(cold, tmp_path) -> Path:
    """A cache as the cold process left it, this test's own to damage."""
    return Path(shutil.copytree(cold[0], tmp_path / "cache"))


def test_a_second_process_compiles_nothing_and_gets_the_same_rows(cold, filled, memory_rows):
    _, first = cold
    warm, _ = probe(filled)
    assert first["compile_due"] and first["misses"] >= 1 and first["hits"] == 0
    assert not warm["compile_due"] and warm["hits"] >= 1 and warm["misses"] == 0
    assert not any(first["supervised"])
    assert warm["rows"] == first["rows"] == memory_rows


def test_a_damaged_module_is_written_again(cold, filled):
    (module,) = filled.glob("k_*.py")
    module.write_text(module.read_text().replace("np.rint(value)", "value"))
    again, _ = probe(filled)
    assert again["compile_due"] and again["rows"] == cold[1]["rows"]
    assert "np.rint(value)" in module.read_text()


def test_a_damaged_numba_entry_is_removed_and_compiled_again(cold, filled):
    entries = list((filled / "__pycache__").glob("k_*.nb[ic]"))
    assert entries
    for entry in entries:
        entry.write_bytes(b"garbage")
    again, err = probe(filled)
    assert again["rows"] == cold[1]["rows"]
    warm, _ = probe(filled)  # and the entries written anew serve the next one
    assert warm["hits"] >= 1 and warm["rows"] == cold[1]["rows"]


def test_a_cache_that_cannot_be_written_compiles_in_memory_with_one_warning(tmp_path, memory_rows):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    result, err = probe(blocker / "cache")
    warnings = [line for line in err.splitlines() if line.strip()]
    assert len(warnings) == 1 and warnings[0].startswith("warning: the batch kernel cache")
    assert "compiling in memory" in warnings[0]
    assert result["rows"] == memory_rows
