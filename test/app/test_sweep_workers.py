"""app/sweep_workers.py: the cold start's line says what happens to the kernel it
compiles: kept in the cache it names, or compiled in memory where the cache cannot be
used (it named the cache regardless before, after the warning that it could not)."""

from __future__ import annotations

from precision_stage_ros.app.sweep_workers import compile_note
from precision_stage_ros.evaluate import batch
from precision_stage_ros.evaluate.kernel_cache import CACHE_VARIABLE
from precision_stage_ros.params.config import load_scenario


def structure():
    scenario = load_scenario(overrides={"stage": {"duration_s": 0.01}})
    (found,) = batch.kernel_structures([(scenario.stage, scenario.controller)], None)
    return found


def test_a_cold_start_names_the_cache_that_keeps_the_kernel(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_VARIABLE, str(tmp_path / "cache"))
    monkeypatch.setattr(batch, "_FILES", {})  # this process's answers for the real cache
    note = compile_note(structure())
    assert note.startswith("sweep: compiling the batch kernel (once:")
    assert f"numba keeps it in {tmp_path / 'cache'} for the next sweep" in note
    assert list((tmp_path / "cache").glob("*.py"))  # and the module is there for numba


def test_a_cache_that_cannot_be_used_is_not_named_as_keeping_the_kernel(
    tmp_path, monkeypatch, capsys
):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    monkeypatch.setenv(CACHE_VARIABLE, str(blocker / "cache"))
    monkeypatch.setattr(batch, "_FILES", {})
    monkeypatch.setattr(batch, "_WARNED", set())
    note = compile_note(structure())
    assert note.startswith("sweep: compiling the batch kernel in memory")
    assert "next sweep compiles it again" in note and str(blocker) not in note
    warning = capsys.readouterr().err.strip()
    assert warning.startswith("warning: the batch kernel cache") and str(blocker) in warning
