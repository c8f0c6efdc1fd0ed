"""Write the value types' fields from the schema, as generate_parameter_library does.

``python -m precision_stage_ros.params.generate [docs/parameters.md]`` rewrites
``params/fields.py`` (and the parameter tables of the file it is given);
``test/params/test_generate.py`` and ``test/test_docs.py`` fail when those are not
what this writes, so a parameter is declared once (in ``schema.py``) and its field
and its documentation follow. ``make generate`` runs it.
"""

from __future__ import annotations

import sys
import textwrap
from collections.abc import Sequence
from pathlib import Path

from .schema import CONTROLLER_SCHEMA, SCHEMAS, STAGE_SCHEMA, ParamSpec, ParamType, markdown_table

FIELDS_FILE = Path(__file__).with_name("fields.py")

_PYTHON_TYPES = {
    ParamType.BOOL: "bool",
    ParamType.INTEGER: "int",
    ParamType.DOUBLE: "float",
    ParamType.STRING: "str",
    ParamType.INTEGER_ARRAY: "tuple[int, ...]",
    ParamType.DOUBLE_ARRAY: "tuple[float, ...]",
    ParamType.STRING_ARRAY: "tuple[str, ...]",
}

_HEADER = '''"""The fields of the parameter value types, written from ``schema.py``: do not edit.

``python -m precision_stage_ros.params.generate`` rewrites this file; a test fails
when it is not current. The checks and properties are in ``values.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

from .modes import ControlMode

__all__ = ["ControlMode", "ControllerFields", "StageFields"]
'''


def _docstring(spec: ParamSpec) -> str:
    unit = f" [{spec.unit}]" if spec.unit else ""
    text = f"{spec.description}{unit}"
    assert '"""' not in text and not text.endswith('"'), spec.name
    lines = textwrap.wrap(text, width=100 - 4 - 6)
    return "\n".join(
        ("    " + ('"""' if n == 0 else "") + line + ('"""' if n == len(lines) - 1 else ""))
        for n, line in enumerate(lines)
    )


def value_type_source(class_name: str, doc: str, schema: Sequence[ParamSpec]) -> str:
    lines = [
        "",
        "",
        "@dataclass(frozen=True, kw_only=True)",
        f"class {class_name}:",
        f'    """{doc}"""',
        "",
    ]
    for spec in schema:
        if not spec.core:
            continue
        lines.append(f"    {spec.name}: {spec.value_type or _PYTHON_TYPES[spec.type]}")
        lines.append(_docstring(spec))
    return "\n".join(lines) + "\n"


def fields_source() -> str:
    return (
        _HEADER
        + value_type_source("StageFields", "The stage node's model parameters.", STAGE_SCHEMA)
        + value_type_source(
            "ControllerFields", "The controller node's model parameters.", CONTROLLER_SCHEMA
        )
    )


TABLES_BEGIN, TABLES_END = "<!-- parameters:begin -->\n", "\n<!-- parameters:end -->"


def parameter_tables() -> str:
    """docs/parameters.md's parameter section: one table per node."""
    return "\n\n".join(markdown_table(n, s) for n, s in SCHEMAS.items())


def with_parameter_tables(readme: str) -> str:
    begin = readme.index(TABLES_BEGIN) + len(TABLES_BEGIN)
    return readme[:begin] + parameter_tables() + readme[readme.index(TABLES_END) :]


def main(argv: Sequence[str] = ()) -> int:
    FIELDS_FILE.write_text(fields_source(), encoding="utf-8")
    print(f"wrote {FIELDS_FILE}", file=sys.stderr)
    for name in argv:
        path = Path(name)
        path.write_text(with_parameter_tables(path.read_text(encoding="utf-8")), encoding="utf-8")
        print(f"wrote {path}'s parameter tables", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
