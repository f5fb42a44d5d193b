"""The documentation: Markdown tables that render, and no pointer outside the repository."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).parent.parent
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
if (ROOT / "results" / "README.md").exists():
    DOCUMENTS.append(ROOT / "results" / "README.md")


def _cells(line: str) -> list[str]:
    """Split a table row on the pipes GitHub's Markdown splits on (all but escaped ones)."""
    body = line.strip()
    body = body[1:] if body.startswith("|") else body
    body = body[:-1] if body.endswith("|") and not body.endswith("\\|") else body
    return re.split(r"(?<!\\)\|", body)


def _tables(text: str) -> list[list[str]]:
    tables, current = [], []
    for line in text.splitlines():
        if line.lstrip().startswith("|"):
            current.append(line)
        elif current:
            tables.append(current)
            current = []
    if current:
        tables.append(current)
    return tables


DELIMITER = re.compile(r"\|?\s*:?-+:?\s*(\|\s*:?-+:?\s*)*\|?")


@pytest.mark.parametrize("path", DOCUMENTS, ids=lambda p: p.name)
def test_markdown_tables_have_one_cell_count(path):
    """A table renders only if its header has as many cells as its delimiter row."""
    tables = [t for t in _tables(path.read_text()) if len(t) >= 2 and DELIMITER.fullmatch(t[1])]
    for table in tables:
        header = _cells(table[0])
        for row in table[1:]:
            assert len(_cells(row)) == len(header), (path.name, table[0], row)


def test_the_splitter_sees_an_unescaped_pipe():
    assert len(_cells("| mean |v| [rad/s] | b |")) == 4
    assert len(_cells(r"| mean \|v\| [rad/s] | b |")) == 2


def test_the_project_does_not_point_outside_itself():
    sources = [*DOCUMENTS, *(ROOT / "dpl_aug_env").rglob("*.py")]
    offenders = [str(p.relative_to(ROOT)) for p in sources if "notes/" in p.read_text()]
    assert offenders == []


@pytest.mark.slow
def test_the_readme_snippets_run_as_written(tmp_path):
    """Every Python block of the README, in order, in one fresh interpreter.

    The dataset block reads ``out/data``: a two-episode dataset is written there first (in a
    scratch folder that is the working directory).
    """
    import subprocess
    import sys

    from dpl_aug_env.cli import main

    assert main(["demos", "--episodes", "2", "--max-steps", "5", "--keep", "all",
                 "--out", str(tmp_path / "out" / "data"), "--no-progress"]) == 0  # fmt: skip
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    assert len(blocks) >= 6
    script = "\n".join(f"# block {i}\n{block}" for i, block in enumerate(blocks))
    # The last block (SARNN at 2x through the MPC) says what it ends with in a comment.
    script += '\nprint("last:", info["is_success"], round(float(info["task_time"]), 1))\n'
    done = subprocess.run(
        [sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True,
        timeout=600, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    assert "True 290 290" in done.stdout  # the runner snippet's printed line, as the README says
    promised = re.search(
        r"policy\.last_enc_points  # True, ([0-9.]+)(?:-([0-9.]+))? s,", blocks[-1]
    )
    assert promised, "the SARNN snippet's last line says what it ends with"
    ended = re.search(r"^last: (True|False) ([0-9.]+)$", done.stdout, re.M)
    assert ended and ended.group(1) == "True", done.stdout
    # A closed-loop SARNN episode ends some ticks earlier or later with the CPU's kernels; the
    # range is what the machines it ran on gave, more than a second beyond it is another result.
    low = float(promised.group(1))
    high = float(promised.group(2) or low)
    assert low - 1.0 <= float(ended.group(2)) <= high + 1.0, (ended.group(2), low, high)
