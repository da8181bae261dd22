"""The one writer of docs/benchmarks.md: each benchmark script owns a section between markers."""

from __future__ import annotations

import re
from pathlib import Path

HEADER = "# Benchmarks\n\nEach section is written by the script it names; do not edit by hand.\n"


def replace_section(text: str, marker: str, body: str) -> str:
    """``text`` with the part between ``<!-- marker -->`` and ``<!-- /marker -->`` set to ``body``.

    The section is appended when the markers are absent; everything else is left as it was.
    """
    start, end = f"<!-- {marker} -->", f"<!-- /{marker} -->"
    block = f"{start}\n{body.strip()}\n{end}"
    pattern = re.compile(re.escape(start) + r".*?" + re.escape(end), re.DOTALL)
    if pattern.search(text):
        return pattern.sub(lambda _: block, text, count=1)
    if not text.strip():
        text = HEADER
    return text.rstrip("\n") + "\n\n" + block + "\n"


def write_section(path: Path, marker: str, body: str) -> None:
    """Replace (or append) the ``marker`` section of the Markdown file ``path``."""
    path = Path(path)
    text = path.read_text(encoding="utf-8") if path.exists() else ""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(replace_section(text, marker, body), encoding="utf-8")
