"""The user-facing docs: no unfilled placeholders, no links into the developers' ``../shared``
folder (users never see it), and every relative link points at a file of the repository."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
PLACEHOLDER = re.compile(r"\bSEE_[A-Z_]+\b|\bTODO\b|\bTBD\b|\bFIXME\b|\bPENDING\b|\?\?\?")
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


def test_docs_have_no_placeholders() -> None:
    bad = [f"{p.relative_to(ROOT)}:{i}: {line.strip()}"
           for p in DOCS for i, line in enumerate(p.read_text().splitlines(), 1)
           if PLACEHOLDER.search(line)]  # fmt: skip
    assert not bad, "unfilled placeholders:\n" + "\n".join(bad)


def test_docs_do_not_point_at_the_developers_shared_folder() -> None:
    bad = [str(p.relative_to(ROOT)) for p in DOCS if "../shared" in p.read_text()]
    assert not bad, bad


def test_relative_links_resolve() -> None:
    bad = []
    for p in DOCS:
        for target in LINK.findall(p.read_text()):
            if "://" in target or target.startswith("mailto:"):
                continue
            if not (p.parent / target).exists():
                bad.append(f"{p.relative_to(ROOT)} -> {target}")
    assert not bad, "broken links:\n" + "\n".join(bad)
