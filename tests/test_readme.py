"""The README and docs/ as a new user reads them: the first block is the two commands
(``.ci/run`` runs the second one), and every picture and page they link to exists."""

from __future__ import annotations

import re

from tests.conftest import REPO

_LINK = re.compile(r"\]\(([^)\s]+)\)")


def _pages():
    return [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


def test_the_readme_opens_with_the_two_commands():
    text = (REPO / "README.md").read_text()
    first = re.search(r"```bash\n(.*?)```", text, re.S).group(1).strip().splitlines()
    assert first == ['pip install -e . && rig demo', 'pip install -e ".[test]" && pytest']
    # .ci/run runs exactly the README's test command
    ci = (REPO / ".ci" / "run").read_text().strip().splitlines()[-1]
    assert ci == first[1]
    # what the first screen shows comes next: a picture, before any task
    shot = text.index("![", text.index("## The first screen"))
    assert shot < text.index("### 1. ")


def test_every_linked_file_exists():
    missing = []
    for page in _pages():
        for target in _LINK.findall(page.read_text()):
            if target.startswith(("http://", "https://", "#")):
                continue
            path = (page.parent / target.split("#")[0]).resolve()
            if not path.exists():
                missing.append(f"{page.relative_to(REPO)}: {target}")
    assert not missing, missing


def test_every_doc_page_is_linked_from_the_readme():
    text = (REPO / "README.md").read_text()
    unlinked = [p.name for p in (REPO / "docs").glob("*.md") if f"(docs/{p.name})" not in text]
    assert not unlinked, unlinked
