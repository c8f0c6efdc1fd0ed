"""Output files are never replaced silently (issue 25): an existing --csv, --plot or
--write target is refused before any work, with one error line, unless --overwrite,
as an existing MCAP log is."""

from __future__ import annotations

import pytest

from precision_stage_ros.app.cli import main


@pytest.fixture(scope="module")
def short_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("outputs") / "run.mcap"
    assert (
        main(["simulate", "--mode", "fixed", "--set", "stage.duration_s=0.1", "--mcap", str(path)])
        == 0
    )
    return path


@pytest.mark.parametrize(
    "argv",
    [
        ["analyze", "{log}", "--csv", "{out}"],
        ["analyze", "{log}", "--plot", "{out}.png"],
        ["simulate", "--set", "stage.duration_s=0.05", "--mode", "fixed", "--csv", "{out}"],
        ["layout", "--write", "{out}"],
        ["compare", "{log}", "{log}", "--plot", "{out}.png"],
    ],
)
def test_an_existing_output_is_refused_unless_overwrite(tmp_path, capsys, short_log, argv):
    out = tmp_path / "existing"
    target = out.with_suffix(".png") if "{out}.png" in argv else out
    target.write_bytes(b"keep me")
    words = [w.format(log=short_log, out=out) for w in argv]
    assert main(words) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "--overwrite" in err
    assert target.read_bytes() == b"keep me"
    assert main([*words, "--overwrite"]) == 0
    capsys.readouterr()
    assert target.read_bytes() != b"keep me"


def test_a_long_benchmark_says_its_time_and_size_and_a_full_disk_refuses_it(
    tmp_path, capsys, monkeypatch
):
    # Issue 25: a 2000 s benchmark (9 h, 7 GB) started with no word of either.
    import shutil
    from collections import namedtuple

    from precision_stage_ros.app.commands.benchmark import estimate_the_run
    from precision_stage_ros.errors import ConfigError
    from precision_stage_ros.params.config import load_scenario

    long = load_scenario(overrides={"stage": {"duration_s": 2000.0}})
    estimate_the_run(long, tmp_path, modes=2)
    err = capsys.readouterr().err
    assert "2 run(s) of 20,000,000 samples: about 11.1 h and 13.2 GB of log" in err
    estimate_the_run(load_scenario(), tmp_path, modes=2)  # the benchmark: nothing to say
    assert capsys.readouterr().err == ""
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda _p: usage(1e12, 1e12 - 1e9, 1e9))
    with pytest.raises(ConfigError, match="need about 13.2 GB, and .* has 1.0 GB free"):
        estimate_the_run(long, tmp_path, modes=2)
