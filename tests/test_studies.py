"""Each study states its question, command, result and decision, and leans on no other study."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

STUDIES = Path(__file__).resolve().parent.parent / "studies"
SECTIONS = ("## Question", "## Command", "## Result", "## Decision")


def _folders() -> list[Path]:
    return sorted(p for p in STUDIES.iterdir() if p.is_dir() and not p.name.startswith((".", "_")))


def _imported_roots(source: Path) -> set[str]:
    """Top-level names of the modules ``source`` imports (absolute imports only)."""
    roots = set()
    for node in ast.walk(ast.parse(source.read_text(), filename=str(source))):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
    return roots


def readme_problems(folder: Path) -> list[str]:
    """List what a study's folder lacks: its README, a section, a table in its result, a script."""
    problems = []
    readme = folder / "README.md"
    if not readme.is_file():
        return [f"{folder.name}: no README.md"]
    text = readme.read_text()
    headings = re.findall(r"^## .+$", text, flags=re.MULTILINE)
    for section in SECTIONS:
        if section not in headings:
            problems.append(f"{folder.name}: README.md has no '{section}' section")
    if not problems:
        result = text.split("## Result", 1)[1].split("\n## ", 1)[0]
        if not re.search(r"^\|.*\|\s*$\n^\|[\s:|-]+\|\s*$", result, flags=re.MULTILINE):
            problems.append(f"{folder.name}: the Result section has no table")
    if not list(folder.glob("*.py")):
        problems.append(f"{folder.name}: no run.py (or other script)")
    return problems


def sibling_imports(folder: Path) -> list[str]:
    """List the imports in ``folder``'s scripts of another study's modules (its own are allowed).

    ``studies/_shared/`` is not a study: its modules are what several studies share.
    """
    studies = {p.name for p in folder.parent.iterdir() if p.is_dir() and not p.name.startswith("_")}
    own = {p.stem for p in folder.glob("*.py")}
    others = {
        p.stem for name in studies - {folder.name} for p in (folder.parent / name).glob("*.py")
    }
    found = []
    for script in sorted(folder.glob("*.py")):
        for root in sorted(_imported_roots(script)):
            if root in studies - {folder.name} or (root in others and root not in own):
                found.append(f"{folder.name}/{script.name} imports {root}")
            if root in ("studies", "benchmarks"):
                found.append(f"{folder.name}/{script.name} imports {root}")
    return found


def test_there_are_studies_and_benchmarks_holds_none():
    names = [p.name for p in _folders()]
    assert len(names) >= 10
    assert "grasp_variants" in names and "hold_check" in names
    benchmarks = STUDIES.parent / "benchmarks"
    left = sorted(p.name for p in benchmarks.glob("*.py")) if benchmarks.is_dir() else []
    assert set(left) <= {"oracle_attention.py", "supervised_attention.py"}, left


@pytest.mark.parametrize("folder", _folders(), ids=lambda p: p.name)
def test_each_study_states_its_question_command_result_and_decision(folder):
    assert readme_problems(folder) == []


def test_the_studies_import_nothing_from_each_other():
    assert [problem for folder in _folders() for problem in sibling_imports(folder)] == []


def test_the_checks_catch_a_bad_study(tmp_path):
    good = tmp_path / "good"
    good.mkdir()
    (good / "helper.py").write_text("X = 1\n")
    (good / "run.py").write_text(
        "import helper\nimport numpy as np\nfrom dpl_aug_env import stats\n"
    )
    (good / "README.md").write_text(
        "# Good\n\n## Question\n\nq\n\n## Command\n\nc\n\n## Result\n\n| a | b |\n|---|---|\n"
        "| 1 | 2 |\n\n## Decision\n\nd\n"
    )
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "run.py").write_text("from helper import X\nimport good.run\nfrom . import run\n")
    (bad / "README.md").write_text("# Bad\n\n## Question\n\n## Result\n\nno table\n")
    assert readme_problems(good) == []
    assert sibling_imports(good) == []
    assert readme_problems(bad) == [
        "bad: README.md has no '## Command' section",
        "bad: README.md has no '## Decision' section",
    ]
    assert sibling_imports(bad) == ["bad/run.py imports good", "bad/run.py imports helper"]
    (bad / "README.md").write_text("".join(f"{s}\n\nx\n\n" for s in SECTIONS))
    assert readme_problems(bad) == ["bad: the Result section has no table"]
    (bad / "run.py").unlink()
    assert readme_problems(bad) == [
        "bad: the Result section has no table",
        "bad: no run.py (or other script)",
    ]
