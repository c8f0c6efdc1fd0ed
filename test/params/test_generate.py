"""The value types' fields are written from the schema, and the file is current."""

from __future__ import annotations

from dataclasses import fields

from precision_stage_ros.params.generate import FIELDS_FILE, fields_source
from precision_stage_ros.params.schema import CONTROLLER_SCHEMA, STAGE_SCHEMA
from precision_stage_ros.params.values import ControllerParams, StageParams


def test_the_fields_file_is_what_the_schema_writes():
    """If this fails, the schema changed: run
    ``python -m precision_stage_ros.params.generate`` and commit fields.py."""
    assert FIELDS_FILE.read_text(encoding="utf-8") == fields_source()


def test_every_model_parameter_is_a_field_in_schema_order():
    for cls, schema in ((StageParams, STAGE_SCHEMA), (ControllerParams, CONTROLLER_SCHEMA)):
        assert [f.name for f in fields(cls)] == [spec.name for spec in schema if spec.core]
