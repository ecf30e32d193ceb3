"""Writing a benchmark's table into docs/BENCHMARKS.md: one section per benchmark, the others left alone."""

from __future__ import annotations

import re
from pathlib import Path


def write_section(path: Path, heading: str, body: str) -> None:
    """Replace (or add) the section under ``heading`` (``"## Environment speed"``) of the Markdown file ``path``."""
    text = path.read_text() if path.exists() else "# Benchmarks\n"
    section = f"{heading}\n\n{body.strip()}\n"
    pattern = re.compile(rf"^{re.escape(heading)}\s*\n.*?(?=^## |\Z)", re.S | re.M)
    if pattern.search(text):
        text = pattern.sub(lambda _: section + "\n", text, count=1).rstrip("\n") + "\n"
    else:
        text = text.rstrip("\n") + "\n\n" + section
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def write_benchmark(path: Path, heading: str, description: str, command: str, result: str, machine: str) -> None:
    """A benchmark's section: what it measures, the command that printed the table, the table, the machine."""
    write_section(path, heading, f"{description}\n\n```\n{command}\n```\n\n{result}\n\nMeasured on: {machine}.")
    print(f"wrote the table under '{heading}' in {path}")
