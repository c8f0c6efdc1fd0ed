"""The README's parameter tables are the schema's."""

from __future__ import annotations

from precision_stage_ros.params.generate import TABLES_BEGIN, TABLES_END, parameter_tables

from .conftest import REPO


def test_readme_parameter_tables_match_the_schema():
    text = (REPO / "README.md").read_text(encoding="utf-8")
    section = text[text.index(TABLES_BEGIN) + len(TABLES_BEGIN) : text.index(TABLES_END)]
    assert section == parameter_tables(), "stale: run make generate"
