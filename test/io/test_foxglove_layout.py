"""The shipped Foxglove layout: generated from the topic contract, naming only topics
and fields that exist, each plotted path reading the element its label names."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from precision_stage_ros.app.cli import main
from precision_stage_ros.errors import ConfigError
from precision_stage_ros.io.cdr import decode_joint_state
from precision_stage_ros.io.foxglove_layout import (
    SCRIPT_INPUTS,
    SCRIPT_OUTPUT,
    build_layout,
    check_layout,
    layout_text,
    message_paths,
    read_layout,
)
from precision_stage_ros.io.messages import STATUS_FIELDS, StatusRecord, message_shapes
from precision_stage_ros.io.topics import ESTIMATES, STATUS, TYPES
from precision_stage_ros.params.config import load_scenario

SHIPPED = Path(__file__).resolve().parents[2] / "config" / "foxglove" / "precision_stage.json"
NAMES = load_scenario().controller.estimate_names


def test_the_shipped_layout_is_the_generated_one():
    # Regenerate with: precision-stage layout --write config/foxglove/precision_stage.json
    assert SHIPPED.read_text() == layout_text(NAMES)


def test_the_shipped_layout_names_only_what_exists():
    document = read_layout(SHIPPED)
    assert check_layout(document, NAMES) == []
    topics = {use.path.split(".")[0] for use in message_paths(document)}
    # Everything the issue asks to see: errors, force, estimates, flags, excitation.
    assert {STATUS, ESTIMATES, "/stage/state", SCRIPT_OUTPUT} <= topics
    assert set(SCRIPT_INPUTS) <= set(TYPES)


def test_each_status_path_reads_the_element_its_label_names():
    """Decode a status message whose every field holds a distinct value, and read it
    through each plotted path: the value must be the labelled field's."""
    record = StatusRecord(*[float(i + 1) for i in range(len(STATUS_FIELDS))])
    data = message_shapes(NAMES).status(0, record.vector(), (), ())
    position = decode_joint_state(data).position
    document = build_layout(NAMES)
    checked = 0
    for panel in document["configById"].values():
        for series in panel.get("paths", ()):
            path = series["value"]
            if not path.startswith(STATUS + ".position["):
                continue
            index = int(path.split("[")[1].rstrip("]"))
            label_field = series["label"].split()[0]
            expected = {
                "measured": "error_m",
                "u": "force_n" if "applied" in series["label"] else "unsaturated_force_n",
                "d": "excitation_n",
            }.get(label_field, label_field)
            assert position[index] == getattr(record, expected), (path, series["label"])
            checked += 1
    assert checked >= 9


def test_estimates_are_plotted_by_name_with_their_true_values():
    document = build_layout(NAMES)
    for i, name in enumerate(NAMES):
        paths = [s["value"] for s in document["configById"][f"Plot!estimate_{name}"]["paths"]]
        assert paths == [f"{ESTIMATES}.position[{i}]", f"{SCRIPT_OUTPUT}.true_{name}"]
    # A scenario with more ripple harmonics gets its own estimates' plots.
    more = (*NAMES, "ripple_sin_2_n", "ripple_cos_2_n")
    assert check_layout(build_layout(more), more) == []
    assert check_layout(build_layout(more), NAMES) != []


@pytest.mark.parametrize(
    ("path", "needle"),
    [
        ("/controller/statu.position[1]", "no such topic"),
        ("/controller/status.position[18]", "has 18 element(s)"),
        ("/controller/status.effort[0]", "fills no 'effort'"),
        ("/controller/status.position", "has 18 element(s)"),
        ("/stage/state.position[1]", "has 1 element(s)"),
        ("/controller/estimates.position[6]", "has 6 element(s)"),
        (f"{SCRIPT_OUTPUT}.error_m", "output has no field 'error_m'"),
        ("/stage/done", None),
        ("/nowhere", "no such topic"),
    ],
)
def test_a_path_that_names_what_does_not_exist_is_named(path, needle):
    document = build_layout(NAMES)
    document["configById"]["Plot!error"]["paths"][0]["value"] = path
    problems = check_layout(document, NAMES)
    if needle is None:
        assert problems == []
    else:
        assert len(problems) == 1 and needle in problems[0] and path in problems[0], problems


def test_a_script_reading_a_topic_no_node_publishes_is_named():
    document = build_layout(NAMES)
    node = document["userNodes"]["precision_stage"]
    node["sourceCode"] = node["sourceCode"].replace('"/stage/state"', '"/stage/stat"', 1)
    assert check_layout(document, NAMES) == [
        "user script 'precision_stage' reads /stage/stat, which no node publishes"
    ]


def test_files_that_are_not_layouts(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"configById": ')
    with pytest.raises(ConfigError, match="is not JSON"):
        read_layout(bad)
    bad.write_text("[1, 2]")
    with pytest.raises(ConfigError, match="not a Foxglove layout"):
        read_layout(bad)
    with pytest.raises(ConfigError, match="FileNotFoundError"):
        read_layout(tmp_path / "missing.json")


def test_the_layout_command(tmp_path, capsys):
    written = tmp_path / "layout.json"
    assert main(["layout", "--write", str(written)]) == 0
    assert written.read_text() == layout_text(NAMES)
    assert main(["layout", str(written)]) == 0
    assert "PASS" in capsys.readouterr().out
    wrong = json.loads(written.read_text())
    wrong["configById"]["Plot!force"]["paths"][0]["value"] = "/controller/status.position[40]"
    written.write_text(json.dumps(wrong))
    assert main(["layout", str(written)]) == 1
    out, err = capsys.readouterr()
    assert "FAIL Plot!force: /controller/status.position[40]" in out
    assert err.startswith("error: ") and err.count("\n") == 1
    written.write_text("not json")
    assert main(["layout", str(written)]) == 2
    out, err = capsys.readouterr()
    assert err.startswith("error: layout") and "is not JSON" in err and err.count("\n") == 1
