"""The README's promises: its test command is the one CI runs, and every file it or docs/ link to
exists (its Python snippet runs in tests/test_rollout.py, which compiles the same programs)."""

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
README = REPO / "README.md"


def _blocks(language: str) -> list[str]:
    return re.findall(rf"^```{language}\n(.*?)^```", README.read_text(), re.S | re.M)


def test_ci_runs_the_readme_test_command():
    install_and_run, install_and_test = _blocks("bash")[0].strip().splitlines()
    assert install_and_run.endswith(".venv/bin/evoloco evolve")
    ci = (REPO / ".ci" / "run").read_text().strip().splitlines()
    assert ci[-1] == install_and_test


@pytest.mark.parametrize(
    "page", ["README.md", *sorted(str(p.relative_to(REPO)) for p in (REPO / "docs").glob("*.md"))]
)
def test_links_point_at_files_that_exist(page):
    path = REPO / page
    targets = re.findall(r"\]\(([^)\s]+)\)", path.read_text())
    local = [t.split("#")[0] for t in targets if not re.match(r"[a-z]+:", t) and t[0] != "#"]
    missing = [t for t in local if not (path.parent / t).exists()]
    assert not missing, missing
    assert local or page != "README.md"
