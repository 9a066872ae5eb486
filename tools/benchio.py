"""Shared output for benchmarks: an aligned text table on stdout and the same in a file."""

from __future__ import annotations

import math
import platform
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from tools.jsonout import dumps

DEFAULT_DIR = Path("bench_results")


def _cell(value: Any) -> str:
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return f"{value:.4g}" if abs(value) < 1e5 else f"{value:.0f}"
    return str(value)


def format_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[str] | None = None,
                 title: str | None = None) -> str:
    """A GitHub-markdown table of `rows` (dicts) over `columns` (default: keys of row 0)."""
    if not rows:
        return f"{title or ''}\n(no rows)\n"
    cols = list(columns or rows[0].keys())
    cells = [[_cell(r.get(c, "")) for c in cols] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]
    lines = []
    if title:
        lines += [f"### {title}", ""]
    lines.append("| " + " | ".join(c.ljust(w) for c, w in zip(cols, widths, strict=True)) + " |")
    lines.append("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for row in cells:
        lines.append("| " + " | ".join(v.ljust(w) for v, w in zip(row, widths, strict=True))
                     + " |")
    return "\n".join(lines) + "\n"


def machine_line() -> str:
    return (f"{time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())} "
            f"python {platform.python_version()} on {platform.machine()}")


def write_report(name: str, text: str, payload: Any, out_dir: str | Path | None = None) -> Path:
    """Write `text` to <dir>/<name>.md and `payload` to <dir>/<name>.json; return the .md."""
    directory = Path(out_dir) if out_dir is not None else DEFAULT_DIR
    directory.mkdir(parents=True, exist_ok=True)
    md = directory / f"{name}.md"
    md.write_text(f"<!-- {machine_line()} -->\n{text}", encoding="utf-8")
    (directory / f"{name}.json").write_text(dumps(payload) + "\n",
                                            encoding="utf-8")
    return md


def publish(name: str, text: str, payload: Any, out_dir: str | Path | None,
            as_json: bool) -> Path:
    """Write the report files, then print the JSON payload (`--json`) or the table."""
    path = write_report(name, text, payload, out_dir)
    if as_json:
        print(dumps(payload, indent=1))
    else:
        print(text)
        print(f"written to {path}")
    return path
