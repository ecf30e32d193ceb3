"""
Put the tables of docs/results/tables/ into docs/RESULTS.md, between its markers

    <!-- table: paper.md -->
    ...
    <!-- end table -->

so that the document shows what `bash docs/results/run_study.sh collect` last wrote. Run by that stage.
"""

from __future__ import annotations

import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]
MARKER = re.compile(r"(<!-- table: (?P<name>[\w./-]+) -->\n)(?P<body>.*?)(<!-- end table -->)", re.DOTALL)


def fill(document: str, tables: pathlib.Path) -> tuple[str, list[str]]:
    """The document with every marked block replaced by its table; and the names of the tables not found."""
    missing: list[str] = []

    def replace(match: re.Match[str]) -> str:
        path = tables / match["name"]
        if not path.is_file():
            missing.append(match["name"])
            return match[0]
        return f"{match[1]}{path.read_text().rstrip()}\n{match[4]}"

    return MARKER.sub(replace, document), missing


def main() -> int:
    path = ROOT / "docs" / "RESULTS.md"
    text, missing = fill(path.read_text(), ROOT / "docs" / "results" / "tables")
    path.write_text(text)
    for name in missing:
        print(f"docs/results/tables/{name} not written yet: its block in docs/RESULTS.md is left as it was",
              file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
