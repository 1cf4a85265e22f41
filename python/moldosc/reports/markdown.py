"""Pieces shared by the Markdown reports."""

from __future__ import annotations

import dataclasses
from pathlib import Path

__all__ = ["Report", "table"]


@dataclasses.dataclass(frozen=True)
class Report:
    """Where a report was written and what it found (``summary.json``'s content)."""

    directory: Path
    markdown: Path
    summary: dict


def table(header: list[str], rows: list[list[str]]) -> str:
    """A Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)
