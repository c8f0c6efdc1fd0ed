"""The README's parameter tables are the schema's."""

from __future__ import annotations

from precision_stage_ros.params.schema import SCHEMAS, markdown_table

from .conftest import REPO


def test_readme_parameter_tables_match_the_schema():
    text = (REPO / "README.md").read_text(encoding="utf-8")
    begin, end = "<!-- parameters:begin -->\n", "\n<!-- parameters:end -->"
    section = text[text.index(begin) + len(begin) : text.index(end)]
    assert section == "\n\n".join(markdown_table(n, s) for n, s in SCHEMAS.items())
