"""The project documents its own readings of the paper and cites only files it contains."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUTSIDE = re.compile(r"VEHICLE\.md|SCENARIOS\.md|DESIGN\.md|\.\./shared")
CITED = re.compile(r"\b(docs/[\w./-]+\.md)\b")


def _tracked() -> list[Path]:
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return [ROOT / line for line in out.splitlines() if (ROOT / line).is_file()]


def _texts() -> dict[Path, str]:
    texts = {}
    for p in _tracked():
        try:
            texts[p] = p.read_text(encoding="utf-8")
        except UnicodeDecodeError:  # a binary file cites nothing
            continue
    return texts


def test_no_file_cites_a_document_the_project_does_not_contain() -> None:
    me = Path(__file__).resolve()
    hits = [f"{p.relative_to(ROOT)}: {m.group(0)}" for p, text in _texts().items() if p != me
            for m in OUTSIDE.finditer(text)]
    assert hits == []


def test_every_cited_document_exists() -> None:
    cited = {m.group(1).rstrip(".") for text in _texts().values() for m in CITED.finditer(text)}
    assert "docs/readings.md" in cited
    assert sorted(c for c in cited if not (ROOT / c).is_file()) == []
