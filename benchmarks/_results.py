"""Result folders shared by the benchmark scripts (run them as ``python benchmarks/<name>.py``)."""
from __future__ import annotations

import json
from pathlib import Path


def complete(folder: Path, meta: str = "scene.json") -> bool:
    """Whether ``folder`` holds a finished scene (or run: ``meta="track.json"``) to reuse."""
    path = folder / meta
    return path.exists() and bool(json.loads(path.read_text()).get("complete"))


def write_summary(folder: Path, lines: list[str], data) -> None:
    """``folder/summary.md`` (the markdown ``lines``), ``folder/summary.json`` (``data``), and
    the table printed."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "summary.md").write_text("\n".join(lines) + "\n")
    (folder / "summary.json").write_text(json.dumps(data, indent=2) + "\n")
    print("\n".join(lines), flush=True)
