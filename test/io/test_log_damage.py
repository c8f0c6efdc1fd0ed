"""A damaged log is named, never read as a different run (issue 11, point 4).

Every check is end to end through the commands: a flipped byte either leaves
``analyze``'s figures exactly as they were, or the damage is stated (refused
with one ``error:`` line, or read with ``--skip-damaged`` and warned about).
"""

from __future__ import annotations

import json
import random
import struct

import pytest

from precision_stage_ros.app.cli import main
from precision_stage_ros.evaluate.simulation import simulate
from precision_stage_ros.io.mcap_log import read_log
from precision_stage_ros.io.mcap_records import Opcode
from precision_stage_ros.io.offline_log import write_simulation_log
from precision_stage_ros.params.config import load_scenario
from precision_stage_ros.params.modes import ControlMode

CHUNK, MESSAGE_INDEX, METADATA = Opcode.CHUNK, Opcode.MESSAGE_INDEX, Opcode.METADATA
SETTLING = ["--settling-time", "0.05"]
FIGURES = (
    "samples",
    "stage_samples",
    "rms_error_um",
    "peak_error_um",
    "true_rms_error_um",
    "true_peak_error_um",
    "max_force_n",
    "saturated_samples",
    "final_estimates",
    "parameter_changes",
    "cut_short",
)


@pytest.fixture(scope="module")
def small_log(tmp_path_factory):
    """0.1 s of the adaptive benchmark in 8 KiB chunks: many chunks (over 100), quick
    to read (the fuzz below reads it 200 times)."""
    out = tmp_path_factory.mktemp("damage")
    scenario = load_scenario(overrides={"stage": {"duration_s": 0.1}}).with_mode(
        ControlMode.ADAPTIVE
    )
    trace = simulate(scenario.stage, scenario.controller, record_estimates=True)
    path = out / "small.mcap"
    write_simulation_log(path, scenario, trace, chunk_size_bytes=8192)
    return path


def records(data: bytes):
    """(offset, opcode, length) of the data section's top-level records."""
    at, out = 8, []
    while at < len(data) - 8:
        opcode, length = struct.unpack_from("<BQ", data, at)
        out.append((at, opcode, length))
        if opcode == 0x0F:  # DataEnd
            break
        at += 9 + length
    return out


def analyze(capsys, path, *extra):
    code = main(["analyze", str(path), "--json", *SETTLING, *extra])
    out, err = capsys.readouterr()
    return code, (json.loads(out) if code == 0 else None), err


def figures(report):
    return {name: report[name] for name in FIGURES}


@pytest.fixture(scope="module")
def original(small_log):
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["analyze", str(small_log), "--json", *SETTLING]) == 0
    report = json.loads(out.getvalue())
    assert report["complete"] and report["damage"] == []
    return figures(report)


def test_the_small_log_has_many_chunks(small_log):
    chunks = [r for r in records(small_log.read_bytes()) if r[1] == CHUNK]
    assert len(chunks) >= 10


def test_a_damaged_chunk_is_named_by_every_command(capsys, small_log, original, tmp_path):
    data = bytearray(small_log.read_bytes())
    chunks = [r for r in records(bytes(data)) if r[1] == CHUNK]
    at, _, length = chunks[len(chunks) // 2]
    data[at + 9 + length - 100] ^= 0x01  # inside its compressed records
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    for argv in (
        ["analyze", str(bad), *SETTLING],
        ["compare", str(bad), *SETTLING],
        ["replay", str(bad)],
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("error: ")
        assert f"chunk {len(chunks) // 2 + 1} of {len(chunks)}" in err
        assert "log time" in err and "/stage/encoder" in err and "--skip-damaged" in err
    # Asked to read the rest, each command says what it left out.
    for argv in (
        ["analyze", str(bad), *SETTLING],
        ["compare", str(bad), *SETTLING],
        ["replay", str(bad)],
    ):
        assert main([*argv, "--skip-damaged"]) == 0
        out, err = capsys.readouterr()
        assert "warning:" in err and f"chunk {len(chunks) // 2 + 1}" in err
        assert "damaged" in out
    code, report, _ = analyze(capsys, bad, "--skip-damaged")
    assert code == 0 and not report["complete"] and report["damage"]
    lost = original["samples"] - report["samples"]
    assert lost > 0, "the damaged chunk's samples are left out, not read"


def test_a_damaged_parameter_record_is_refused(capsys, small_log, tmp_path):
    data = bytearray(small_log.read_bytes())
    metadata = [r for r in records(bytes(data)) if r[1] == METADATA]
    at, _, length = metadata[0]
    # A digit inside a recorded value: the parameter would silently be another.
    text = bytes(data[at : at + 9 + length])
    data[at + text.index(b"0.", 20)] ^= 0x01
    bad = tmp_path / "params.mcap"
    bad.write_bytes(bytes(data))
    code, _, err = analyze(capsys, bad)
    assert code == 2 and "the data section" in err and "parameter" in err


def test_a_damaged_index_loses_nothing(capsys, small_log, original, tmp_path):
    data = bytearray(small_log.read_bytes())
    at, _, length = [r for r in records(bytes(data)) if r[1] == MESSAGE_INDEX][3]
    data[at + 9 + length - 3] ^= 0x10
    bad = tmp_path / "index.mcap"
    bad.write_bytes(bytes(data))
    code, report, err = analyze(capsys, bad)
    assert code == 0 and figures(report) == original
    assert "message index" in err and "nothing is lost" in err


def test_a_damaged_summary_is_read_by_scanning(capsys, small_log, original, tmp_path):
    data = bytearray(small_log.read_bytes())
    data[len(data) - 200] ^= 0x01
    bad = tmp_path / "summary.mcap"
    bad.write_bytes(bytes(data))
    code, report, err = analyze(capsys, bad)
    assert code == 0 and figures(report) == original and "the summary" in err


def test_a_damaged_record_length_hides_nothing(capsys, small_log, tmp_path):
    """A chunk's length field: a scan would lose sync there; the chunk index does not."""
    data = bytearray(small_log.read_bytes())
    chunks = [r for r in records(bytes(data)) if r[1] == CHUNK]
    at = chunks[2][0]
    data[at + 1] ^= 0x04
    bad = tmp_path / "length.mcap"
    bad.write_bytes(bytes(data))
    run = read_log(bad, allow_damage=True)
    assert [d.place.split(" (")[0] for d in run.damage if d.lost] == [f"chunk 3 of {len(chunks)}"]
    # Every other chunk is still read.
    samples = read_log(small_log).counts["/stage/encoder"]
    lost = samples - run.counts["/stage/encoder"]
    assert 0 < lost <= samples // (len(chunks) - 1) + 1


def test_fuzz_flips_and_truncations(capsys, small_log, original, tmp_path):
    """Seeded: byte flips at many offsets and truncations at many lengths. Never a
    traceback; a run that exits 0 has the original figures, or says why not."""
    data = small_log.read_bytes()
    rng = random.Random(20261214)
    bad = tmp_path / "fuzz.mcap"
    outcomes = {"same": 0, "refused": 0, "stated": 0}
    cases = [("flip", rng.randrange(len(data)), rng.randrange(1, 256)) for _ in range(160)]
    cases += [("cut", rng.randrange(len(data)), 0) for _ in range(40)]
    for kind, offset, mask in cases:
        mutated = bytearray(data)
        if kind == "flip":
            mutated[offset] ^= mask
        else:
            del mutated[offset:]
        bad.write_bytes(bytes(mutated))
        skip = rng.random() < 0.3
        code, report, err = analyze(capsys, bad, *(["--skip-damaged"] if skip else []))
        where = f"{kind} at byte {offset} (mask {mask:#04x}, skip={skip})"
        if code != 0:
            assert code == 2 and err.startswith("error: ") and err.count("\n") == 1, where
            outcomes["refused"] += 1
        elif figures(report) == original:
            outcomes["same"] += 1
        else:
            # Different figures only ever with the reason in the report.
            assert report["cut_short"] and not report["complete"], where
            assert kind == "cut" or (skip and report["damage"]), where
            outcomes["stated"] += 1
    print(outcomes)
    assert outcomes["refused"] and outcomes["same"]


@pytest.mark.parametrize("cut", [1, 8])
def test_a_log_cut_short_after_its_data_is_named(capsys, small_log, original, tmp_path, cut):
    # Issue 25: a log cut by one byte got no note. Its data is whole (the figures are
    # the original's), and its end is named.
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(small_log.read_bytes()[:-cut])
    code, report, err = analyze(capsys, bad)
    assert code == 0 and figures(report) == original
    assert "the end of the file" in err and "cut short after its data" in err
