"""The repository stands alone: no tracked file points outside it, and the docs it cites exist.

Scans the files ``git ls-files`` lists (skipped outside a git checkout, e.g. in an sdist).
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Built from pieces so that this file does not match itself.
OUTSIDE = re.compile(re.escape("../" + "shared") + "|" + re.escape("/work/" + "shared"))
SPEC_SECTION = re.compile(r"\bSPEC\s+sections?\s+\d")
# A docs page cited with a section name: docs/model.md, "Robot model".
CITATION = re.compile(r"docs/([\w.-]+\.md),? \"([^\"]+)\"")
DOC_PAGE = re.compile(r"(?<![\w/.])docs/([\w-]+\.md)")


def tracked_text_files() -> list[Path]:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    out = subprocess.run(
        ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split("\n")
    files = []
    for name in filter(None, out):
        path = ROOT / name
        if not path.is_file():
            continue  # deleted in the work tree, not yet committed
        data = path.read_bytes()
        if b"\0" in data[:8192]:
            continue  # binary (PNG figures)
        files.append(path)
    assert len(files) > 50  # the scan really ran over the repository
    return files


def test_no_tracked_file_points_outside_the_repo():
    bad = []
    for path in tracked_text_files():
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if OUTSIDE.search(line) or SPEC_SECTION.search(line):
                bad.append(f"{path.relative_to(ROOT)}:{i}: {line.strip()}")
    assert not bad, "references to files outside the repository:\n" + "\n".join(bad)


def test_cited_docs_pages_and_sections_exist():
    missing = []
    for path in tracked_text_files():
        text = path.read_text(encoding="utf-8")
        for page in DOC_PAGE.findall(text):
            if not (ROOT / "docs" / page).is_file():
                missing.append(f"{path.relative_to(ROOT)} cites docs/{page}, which does not exist")
        for page, section in CITATION.findall(text.replace("\n", " ")):
            doc = ROOT / "docs" / page
            if not doc.is_file():
                continue  # reported above
            headings = [
                ln.lstrip("#").strip()
                for ln in doc.read_text(encoding="utf-8").splitlines()
                if ln.startswith("#")
            ]
            if not any(section.strip("`") in h.replace("`", "") for h in headings):
                missing.append(
                    f'{path.relative_to(ROOT)} cites docs/{page}, "{section}": no such heading'
                )
    assert not missing, "\n".join(missing)


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def test_markdown_links_to_pages_and_anchors_resolve():
    bad = []
    for path in tracked_text_files():
        if path.suffix != ".md":
            continue
        for target in re.findall(r"\]\(([^)\s]+)\)", path.read_text(encoding="utf-8")):
            if "://" in target or target.startswith("mailto:"):
                continue
            page, _, anchor = target.partition("#")
            doc = (path.parent / page).resolve() if page else path
            if not doc.is_file():
                bad.append(f"{path.relative_to(ROOT)}: {target} (no such file)")
                continue
            if anchor and doc.suffix == ".md":
                slugs = {
                    _slug(ln.lstrip("#"))
                    for ln in doc.read_text(encoding="utf-8").splitlines()
                    if ln.startswith("#")
                }
                if anchor not in slugs:
                    bad.append(f"{path.relative_to(ROOT)}: {target} (no such heading)")
    assert not bad, "\n".join(bad)
