"""MCAP logs: standard readers open them; analyze, compare and replay; bad files."""

from __future__ import annotations

import json

import pytest
import yaml

from precision_stage_ros.app.cli import main
from precision_stage_ros.io.mcap_log import read_log
from precision_stage_ros.io.mcap_log_writer import McapLogWriter
from precision_stage_ros.io.topics import COMMAND, ENCODER, ESTIMATES, PER_SAMPLE_TOPICS, STATUS


@pytest.fixture(scope="module")
def sim_logs(tmp_path_factory):
    """The bundled benchmark, both modes, written offline as MCAP."""
    out = tmp_path_factory.mktemp("logs")
    assert main(["simulate", "--mcap", str(out / "run.mcap")]) == 0
    return {"fixed": out / "run-fixed.mcap", "adaptive": out / "run-adaptive.mcap"}


def run_json(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    assert code == 0, err
    return json.loads(out)


def test_analyze_equals_simulate_to_three_decimals(capsys, sim_logs):
    simulated = run_json(capsys, "simulate", "--json")
    for mode, path in sim_logs.items():
        analysed = run_json(capsys, "analyze", str(path), "--json")
        assert analysed["mode"] == mode and analysed["samples"] == 20_000
        for key in ("rms_error_um", "peak_error_um", "max_force_n", "saturated_samples"):
            assert round(analysed[key], 3) == round(simulated[mode][key], 3), key
        for name, value in simulated[mode]["final_estimates"].items():
            assert analysed["final_estimates"][name] == pytest.approx(value, rel=1e-12)
        assert analysed["true_values"]["mass_kg"] == 0.65
        # Parseval: the cumulative amplitude spectrum ends at the RMS.
        assert analysed["cumulative_amplitude_um"] == pytest.approx(
            analysed["rms_error_um"], rel=1e-9
        )
        labels = {line["label"]: line["frequency_hz"] for line in analysed["spectral_lines"]}
        assert labels == {"disturbance": 73.0, "reference 1": 2.0, "reference 2": 5.0}


def test_adaptation_shrinks_the_2_hz_line(capsys, sim_logs):
    lines = {
        mode: {
            ln["label"]: ln["amplitude_um"]
            for ln in run_json(capsys, "analyze", str(path), "--json")["spectral_lines"]
        }
        for mode, path in sim_logs.items()
    }
    assert lines["adaptive"]["reference 1"] < lines["fixed"]["reference 1"]


def test_replay_reproduces_the_log_exactly(capsys, sim_logs):
    out = run_json(capsys, "replay", str(sim_logs["adaptive"]), "--json")
    assert out["samples"] == 20_000
    assert out["max_command_difference_n"] == 0.0
    assert out["max_estimate_difference"] == 0.0


def test_replay_what_if(capsys, sim_logs):
    out = run_json(
        capsys, "replay", str(sim_logs["fixed"]), "--json", "--set", "controller.mode=adaptive"
    )
    assert out["what_if"]["rms_error_um"] == pytest.approx(6.550, abs=5e-4)
    assert out["logged"]["rms_error_um"] == pytest.approx(21.877, abs=5e-4)
    code = main(["replay", str(sim_logs["fixed"]), "--set", "controller.ks=1.0"])
    assert code == 2 and "unknown parameter 'ks'" in capsys.readouterr().err


def test_compare_table(capsys, sim_logs):
    code = main(["compare", str(sim_logs["fixed"]), str(sim_logs["adaptive"])])
    out = capsys.readouterr().out.splitlines()
    assert code == 0 and len(out) == 3
    assert "21.877" in out[1] and "6.550" in out[2]


def test_standard_readers_decode_every_message(sim_logs):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    path = sim_logs["adaptive"]
    with path.open("rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        counts: dict[str, int] = {}
        for _schema, channel, _message, decoded in reader.iter_decoded_messages():
            assert decoded is not None
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        header = reader.get_header()
        assert header.profile == "ros2"
        summary = reader.get_summary()
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr"
            qos = yaml.safe_load(channel.metadata["offered_qos_profiles"])
            assert qos[0]["reliability"] == "reliable"
        for schema in summary.schemas.values():
            assert schema.encoding == "ros2msg"
        assert all(idx.compression == "zstd" for idx in summary.chunk_indexes)
        records = {r.name: r.metadata for r in reader.iter_metadata()}
    for topic in PER_SAMPLE_TOPICS:
        assert counts[topic] == 20_000
    bag = yaml.safe_load(records["rosbag2"]["serialized_metadata"])
    assert bag["storage_identifier"] == "mcap" and bag["message_count"] == sum(counts.values())
    assert {t["topic_metadata"]["name"] for t in bag["topics_with_message_count"]} == set(counts)
    with AnyReader([path]) as any_reader:
        n = sum(1 for _ in any_reader.messages())
    assert n == sum(counts.values())


def test_truncated_log_reads_to_its_last_chunk(capsys, sim_logs, tmp_path):
    data = sim_logs["adaptive"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.7)])
    run = read_log(cut)
    assert not run.complete and "ends early" in run.problem
    assert 0 < run.counts["/stage/encoder"] < 20_000
    code = main(["analyze", str(cut)])
    out = capsys.readouterr().out
    assert code == 0 and "read by scanning, up to the last whole chunk" in out


def _rewrite(src, dst, keep):
    """Copy the log ``src`` to ``dst`` with only the messages ``keep(topic, stamp_ns)`` accepts."""
    from mcap.reader import make_reader

    writer = McapLogWriter(dst)
    channels = {}
    with open(src, "rb") as f:
        reader = make_reader(f)
        for record in reader.iter_metadata():
            if record.name != "rosbag2":
                writer.add_metadata(record.name, record.metadata)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.topic not in channels:
                channels[channel.topic] = writer.add_topic(channel.topic, schema.name)
            if keep(channel.topic, message.log_time):
                writer.write(channels[channel.topic], message.log_time, message.data)
    writer.close()


def test_analysis_pairs_the_encoder_with_answered_samples_by_stamp(capsys, sim_logs, tmp_path):
    """A log that ends early can hold fewer encoder samples than answered ones, and a
    sample the controller missed shifts the two sequences: the error-against-phase
    analysis must pair each answered sample with the encoder sample of its stamp."""
    full = run_json(capsys, "analyze", "--json", str(sim_logs["adaptive"]))
    missed_ns, encoder_end_ns = 1_000_000_000, 1_500_000_000
    answered = (COMMAND, ESTIMATES, STATUS)
    shifted = tmp_path / "shifted.mcap"
    _rewrite(
        sim_logs["adaptive"],
        shifted,
        lambda topic, t: (
            not (topic in answered and t == missed_ns)
            and not (topic == ENCODER and t >= encoder_end_ns)
        ),
    )
    run = read_log(shifted)
    assert run.counts[ENCODER] < run.counts[STATUS] < 20_000
    got = run_json(capsys, "analyze", "--json", str(shifted))
    assert got["samples"] == 19_999
    # Every answered sample the encoder covers enters the phase bins with the position
    # of its own stamp, so the phase analysis equals that of the same log cut at the
    # encoder's end.
    cut = tmp_path / "cut.mcap"
    _rewrite(
        sim_logs["adaptive"],
        cut,
        lambda topic, t: t < encoder_end_ns and not (topic in answered and t == missed_ns),
    )
    expected = run_json(capsys, "analyze", "--json", str(cut))
    assert got["error_vs_phase"] == expected["error_vs_phase"]
    assert got["pitch_coverage"] == expected["pitch_coverage"]
    # The tracking metrics still use every answered sample.
    assert got["rms_error_um"] == pytest.approx(full["rms_error_um"], abs=0.01)
    # Replay steps through every encoder sample, as the controller did, and compares
    # where the log holds the answer: exactly, everywhere the encoder reaches.
    replay = run_json(capsys, "replay", "--json", str(shifted))
    assert replay["samples"] == run.counts[ENCODER] - 1
    assert replay["max_command_difference_n"] == 0.0
    assert replay["max_estimate_difference"] == 0.0


def test_a_node_killed_between_two_publishes(capsys, sim_logs, tmp_path):
    """The command of one sample is logged but not its estimates and status (the
    controller died in between): the topics are paired by stamp, never by position."""
    import numpy as np

    from precision_stage_ros.analysis.replay import replay_controller
    from precision_stage_ros.analysis.report import analyze

    lost_ns = 1_000_000_000
    torn = tmp_path / "torn.mcap"
    _rewrite(
        sim_logs["adaptive"],
        torn,
        lambda topic, t: not (topic in (ESTIMATES, STATUS) and t == lost_ns),
    )
    run = read_log(torn)
    assert run.counts[COMMAND] == 20_000 and run.counts[ESTIMATES] == 19_999
    replay = replay_controller(run)
    assert replay.samples == 20_000
    assert replay.max_command_difference_n == 0.0 and replay.max_estimate_difference == 0.0
    full, cut = analyze(sim_logs["adaptive"]), analyze(torn)
    kept = full.time_s != 1.0
    assert cut.samples == 19_999
    assert np.array_equal(cut.estimate_history, full.estimate_history[kept])
    assert np.array_equal(cut.force_n, full.force_n[kept])
    assert cut.estimates == full.estimates


def test_a_malformed_parameter_record_leaves_the_rest_readable(capsys, sim_logs, tmp_path):
    writer = McapLogWriter(tmp_path / "odd.mcap")
    channel = writer.add_topic("/precision_stage/parameters", "rcl_interfaces/msg/ParameterEvent")
    writer.write(channel, 0, b"\x00\x01\x00\x00\x05")
    writer.close()
    run = read_log(tmp_path / "odd.mcap")
    assert run.counts["/precision_stage/parameters"] == 1
    assert run.parameter_events == [] and run.undecodable_parameter_events == 1


def test_settling_time_against_the_log_length(capsys, sim_logs, tmp_path):
    short = tmp_path / "short.mcap"
    _rewrite(sim_logs["fixed"], short, lambda topic, t: t < 100_000_000)
    code = main(["analyze", "--json", str(short)])
    out, err = capsys.readouterr()
    assert code == 0
    assert err.startswith(
        f"note: log {str(short)!r} ends at 0.0999 s, before the default settling time 0.2 s"
    )
    doc = json.loads(out)
    assert doc["samples"] == 1000 and doc["rms_error_um"] is None
    assert doc["max_force_n"] > 0
    # An explicit settling time after the end is a mistake, not an empty measurement.
    for argv in (["analyze", str(short)], ["compare", str(sim_logs["fixed"]), str(short)]):
        assert main(argv + ["--settling-time", "0.5"]) == 2
        out, err = capsys.readouterr()
        assert out == "" and err == (
            f"error: settling time: value 0.5 s is after the last "
            f"sample of log {str(short)!r} (0.0999 s), so no "
            "sample is settled\n"
        )
    assert main(["analyze", str(short), "--settling-time", "0.05"]) == 0


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        (b"this is not an mcap file at all", "is not an MCAP file"),
        (b"\x89MCAP0\r\n" + b"\x00" * 3, "not a readable MCAP file"),
    ],
)
def test_corrupt_files_are_one_line_errors(capsys, tmp_path, content, needle):
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    assert main(["analyze", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and needle in err and err.count("\n") == 1


def test_foreign_and_empty_logs(capsys, tmp_path):
    foreign = tmp_path / "foreign.mcap"
    writer = McapLogWriter(foreign)
    channel = writer.add_topic("/camera/info", "std_msgs/msg/UInt64")
    writer.write(channel, 0, b"\x00\x01\x00\x00" + (5).to_bytes(8, "little"))
    writer.close()
    assert main(["analyze", str(foreign)]) == 2
    err = capsys.readouterr().err
    assert "unknown topics (/camera/info)" in err and err.count("\n") == 1

    empty = tmp_path / "empty.mcap"
    McapLogWriter(empty).close()
    assert main(["analyze", str(empty)]) == 2
    assert "has no /stage/encoder messages" in capsys.readouterr().err


def test_unwritable_log_path_is_a_clear_error(tmp_path):
    from precision_stage_ros.errors import LogError

    with pytest.raises(LogError, match="cannot write log .*nope"):
        McapLogWriter(tmp_path / "nope" / "run.mcap")


def test_full_disk_is_reported_when_it_happens():
    import os

    from precision_stage_ros.errors import LogError

    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full on this system")
    writer = McapLogWriter("/dev/full", chunk_size_bytes=1024)
    channel = writer.add_topic("/clock", "rosgraph_msgs/msg/Clock")
    with pytest.raises(LogError, match="No space left on device"):
        for k in range(100_000):
            writer.write(channel, k, b"\x00\x01\x00\x00" + bytes(8))
        writer.close()


def test_plots(capsys, sim_logs, tmp_path):
    pytest.importorskip("matplotlib")
    figure = tmp_path / "analysis.png"
    assert main(["analyze", str(sim_logs["adaptive"]), "--plot", str(figure)]) == 0
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    overlay = tmp_path / "compare.png"
    assert (
        main(["compare", str(sim_logs["fixed"]), str(sim_logs["adaptive"]), "--plot", str(overlay)])
        == 0
    )
    assert overlay.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_without_matplotlib_the_rest_is_still_printed(capsys, sim_logs, tmp_path, monkeypatch):
    from precision_stage_ros.analysis import render as analysis

    def missing():
        raise analysis.MissingPlotting()

    monkeypatch.setattr(analysis, "_pyplot", missing)
    figure = tmp_path / "analysis.png"
    assert main(["analyze", str(sim_logs["fixed"]), "--plot", str(figure)]) == 0
    out, err = capsys.readouterr()
    assert "measured error: RMS" in out and "matplotlib is not installed" in err
    assert not figure.exists()
