"""docs/parameters.md's tables are the schema's; the docs cite no path outside the
repository."""

from __future__ import annotations

from precision_stage_ros.params.generate import TABLES_BEGIN, TABLES_END, parameter_tables

from .conftest import REPO


def test_the_parameter_tables_match_the_schema():
    text = (REPO / "docs" / "parameters.md").read_text(encoding="utf-8")
    section = text[text.index(TABLES_BEGIN) + len(TABLES_BEGIN) : text.index(TABLES_END)]
    assert section == parameter_tables(), "stale: run make generate"


def test_the_docs_cite_nothing_outside_the_repository():
    """A reader of a clone has only the clone: no ``../`` path, no machine's own path."""
    for path in [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]:
        text = path.read_text(encoding="utf-8")
        for needle in ("../", "/work/", "shared/reference", "shared/tools", "shared/notes"):
            assert needle not in text, (path.name, needle)
