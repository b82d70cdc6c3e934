#!/usr/bin/env python
"""The label proposals' rules and thresholds as two Markdown tables, from ``annotate/rules.py`` itself: each
action's rule (its docstring) and each threshold with its default and what it measures (its ``#:`` comment), for
docs/notes/annotation.md.

Usage: .venv/bin/python scripts/rules_table.py
"""

from __future__ import annotations

import inspect
import sys
from dataclasses import fields
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from facemap_core.annotate import rules  # noqa: E402


def _one_line(text: str) -> str:
    return " ".join(text.split()).replace("|", "\\|")


def threshold_comments() -> dict[str, str]:
    """Each ``Thresholds`` field's ``#:`` comment (the comment lines just above it)."""
    out: dict[str, str] = {}
    comment: list[str] = []
    for line in inspect.getsource(rules.Thresholds).splitlines():
        s = line.strip()
        if s.startswith("#:"):
            comment.append(s[2:].strip())
        elif comment and ":" in s and "=" in s:
            out[s.split(":")[0].strip()] = " ".join(comment)
            comment = []
    return out


def tables() -> str:
    lines = ["| action | score (positive where the action shows) |", "|---|---|"]
    for action, rule in rules.RULES.items():
        lines.append(f"| `{action}` | {_one_line(inspect.getdoc(rule) or '')} |")
    lines += ["", "| threshold | default | what it measures |", "|---|---|---|"]
    notes = threshold_comments()
    for f in fields(rules.Thresholds):
        lines.append(f"| `{f.name}` | {getattr(rules.DEFAULT, f.name)} | {_one_line(notes.get(f.name, ''))} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.stdout.write(tables())
