"""The README is the front door (issue 21): short, its test command the one CI runs, and every
link in it reaching a chapter of the manual in ``docs/`` and a heading there.

The manual itself is checked by ``mkdocs build --strict`` in ``.ci/run`` (every link and
anchor between chapters); the README is outside MkDocs, so its links are checked here.
"""

from __future__ import annotations

import re
import unicodedata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
#: A Markdown link or image: ``[text](target)``.
LINK = re.compile(r"\]\(([^)\s]+)\)")


def slug(heading: str) -> str:
    """A heading's anchor, as MkDocs' table of contents (Python-Markdown) makes it."""
    text = unicodedata.normalize("NFKD", heading).encode("ascii", "ignore").decode("ascii")
    text = re.sub(r"[^\w\s-]", "", text).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


def anchors(page: Path) -> set[str]:
    return {
        slug(line.lstrip("#").strip())
        for line in page.read_text(encoding="utf-8").splitlines()
        if line.startswith("#")
    }


def test_the_readmes_test_command_is_the_one_ci_runs() -> None:
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    marker = next(i for i, line in enumerate(ci) if line.startswith("# --- the README's test"))
    assert ci[marker + 1] in README.read_text(encoding="utf-8").splitlines()


def test_the_readme_stays_short() -> None:
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 200, f"README.md has {len(lines)} lines: move the detail into docs/"


def test_every_link_in_the_readme_reaches_a_file_and_its_heading() -> None:
    broken = []
    for target in LINK.findall(README.read_text(encoding="utf-8")):
        if re.match(r"[a-z]+:", target):
            continue  # a web address: not this repository's
        file, _, anchor = target.partition("#")
        path = ROOT / file
        if not path.exists():
            broken.append(f"{target}: no such file")
        elif anchor and anchor not in anchors(path):
            broken.append(f"{target}: no heading #{anchor} in {file}")
    assert not broken, "README.md links:\n" + "\n".join(broken)
    assert "docs/architecture.md" in LINK.findall(README.read_text(encoding="utf-8"))
