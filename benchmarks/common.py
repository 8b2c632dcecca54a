"""Shared by the benchmark scripts: merge results into docs/benchmarks.json and keep one
generated section per benchmark in docs/BENCHMARKS.md."""
from __future__ import annotations

import json
import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]
JSON = ROOT / "docs" / "benchmarks.json"
MD = ROOT / "docs" / "BENCHMARKS.md"


def merge_json(res: dict, path: str | pathlib.Path = JSON) -> None:
    """Update the top-level keys of the JSON file at `path` with `res` (created if absent)."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    old = json.loads(path.read_text()) if path.exists() else {}
    old.update(res)
    path.write_text(json.dumps(old, indent=2) + "\n")


def write_section(name: str, body: str, path: str | pathlib.Path = MD) -> None:
    """Replace (or append) the section between `<!-- name -->` markers of the markdown file."""
    path = pathlib.Path(path)
    text = path.read_text() if path.exists() else "# Benchmarks\n"
    start, end = f"<!-- {name} -->", f"<!-- /{name} -->"
    block = f"{start}\n{body.strip()}\n{end}"
    pat = re.compile(re.escape(start) + ".*?" + re.escape(end), re.S)
    text = pat.sub(lambda _: block, text) if pat.search(text) else text.rstrip() + "\n\n" + block + "\n"
    path.write_text(text)

