#!/usr/bin/env python3
"""Print the README's parameter table from the one parameter specification (furniture_dsm.law.param_specs).

``python scripts/param_table.py`` prints the Markdown table; ``tests/test_docs.py`` checks that the
README holds exactly this table, so the table cannot drift from the code.
"""

from __future__ import annotations

import sys

from furniture_dsm.law import param_specs

HEADER = ("| parameter | default | unit | range | meaning, trade-off |", "|---|---|---|---|---|")


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def table() -> str:
    """The Markdown table, one row per parameter of config/params.yaml."""
    rows = list(HEADER)
    for name, spec in param_specs():
        unit = "–" if spec.unit in ("-", "") else spec.unit
        bounds = spec.bounds_text.replace("|", "\\|") or "–"
        rows.append(f"| `{name}` | {_value(spec.default)} | {unit} | {bounds} "
                    f"| {spec.doc.replace('|', chr(92) + '|')} |")
    return "\n".join(rows)


if __name__ == "__main__":
    print(table())
    sys.exit(0)
