"""The documentation: Markdown tables that render, snippets that run, a site that builds."""

import importlib.util
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path
from types import SimpleNamespace

import pytest

ROOT = Path(__file__).parent.parent
DOCUMENTS = [
    ROOT / "README.md",
    *sorted(ROOT.glob("CHANGELOG.md")),
    *sorted((ROOT / "docs").rglob("*.md")),
    *sorted(ROOT.glob("results/README.md")),
    *sorted(ROOT.glob("studies/*/README.md")),
]
README_MAX_LINES = 200
GYMNASIUM_SECTIONS = (
    "Description",
    "Action Space",
    "Observation Space",
    "Rewards",
    "Starting State",
    "Episode End",
    "Arguments",
    "Version History",
)


def _name(path: Path) -> str:
    return str(path.relative_to(ROOT))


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


@pytest.mark.parametrize("path", DOCUMENTS, ids=_name)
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


def test_the_documents_include_the_site_and_the_changelog():
    names = {_name(p) for p in DOCUMENTS}
    assert {"README.md", "CHANGELOG.md", "docs/index.md", "docs/reference/cli.md"} <= names


def test_the_project_does_not_point_outside_itself():
    sources = [*DOCUMENTS, *(ROOT / "dpl_aug_env").rglob("*.py")]
    offenders = [str(p.relative_to(ROOT)) for p in sources if "notes/" in p.read_text()]
    assert offenders == []


def test_the_readme_is_a_front_door():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines"
    text = "\n".join(lines)
    for command in ("./scripts/demo", "./scripts/test"):
        assert command in text


def test_the_changelog_names_the_package_version():
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    releases = re.findall(r"^## \[([^\]]+)\]", (ROOT / "CHANGELOG.md").read_text(), re.M)
    assert releases[:2] == ["Unreleased", version], releases


@pytest.mark.parametrize(
    "name",
    [
        "dpl_aug_env.envs.garment_pick_place:GarmentPickPlaceEnv",
        "dpl_aug_env.envs.garment_pick_place_v1:GarmentPickPlaceV1Env",
        "dpl_aug_env.envs.reach_grasp:GarmentReachGraspEnv",
    ],
)
def test_env_docstrings_have_gymnasiums_sections_in_order(name):
    """Each env documents itself as Gymnasium's envs do, one underlined section per topic."""
    module, cls = name.split(":")
    doc = getattr(importlib.import_module(module), cls).__doc__
    found = re.findall(r"^ {4}(\w[\w ]*)\n {4}-{3,}$", doc, re.M)
    assert tuple(s for s in found if s in GYMNASIUM_SECTIONS) == GYMNASIUM_SECTIONS, found


def test_v1s_version_history_records_the_basket_change_and_the_freeze():
    from dpl_aug_env.envs.garment_pick_place_v1 import GarmentPickPlaceV1Env

    history = GarmentPickPlaceV1Env.__doc__.split("Version History")[1]
    assert "basket" in history and "after v1 was" in history
    assert "frozen" in history and "new id" in history


def _load_hook(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "docs" / "hooks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_cli_reference_renders_every_subcommand():
    from dpl_aug_env.cli import build_parser

    hook = _load_hook("cli_reference")
    page = hook.cli_reference()
    for name, sub in hook._subcommands(build_parser()).items():
        assert f"## `dpl-aug {name}`" in page
        for nested in hook._subcommands(sub):
            assert f"`dpl-aug {name} {nested}`" in page
    assert "usage: dpl-aug evaluate" in page


def test_the_cli_reference_hook_refuses_a_page_without_its_marker():
    hook = _load_hook("cli_reference")
    page = SimpleNamespace(file=SimpleNamespace(src_uri=hook.PAGE))
    with pytest.raises(ValueError, match="lost its marker"):
        hook.on_page_markdown("# CLI reference\n", page, None, None)
    other = SimpleNamespace(file=SimpleNamespace(src_uri="index.md"))
    assert hook.on_page_markdown("# Home\n", other, None, None) == "# Home\n"


def test_the_api_reference_reads_roles_and_doctests_as_markdown():
    hook = _load_hook("docstrings")
    assert hook.plain_roles("see :class:`~dpl_aug_env.envs.GarmentPickPlaceEnv`") == (
        "see `GarmentPickPlaceEnv`"
    )
    assert hook.plain_roles(":func:`dpl_aug_env.robot.arm_limits`") == (
        "`dpl_aug_env.robot.arm_limits`"
    )
    text = "Text.\n\n>>> [1, 2]\n[1, 2]\n\nMore.\n```\n>>> fenced\n```"
    assert hook.fence_doctests(text) == (
        "Text.\n\n```python\n>>> [1, 2]\n[1, 2]\n```\n\nMore.\n```\n>>> fenced\n```"
    )


@pytest.mark.slow
def test_the_site_builds_strict(tmp_path):
    """``mkdocs build --strict``: a broken link, anchor, nav entry or API object fails it."""
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    env = {**os.environ, "PYTHONPATH": path, "NO_MKDOCS_2_WARNING": "1"}
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(tmp_path / "site")],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600, check=False,
    )  # fmt: skip
    output = done.stdout + done.stderr
    assert done.returncode == 0, output[-3000:]
    assert "WARNING" not in output, output[-3000:]
    for page in ("index.html", "reference/cli/index.html", "reference/api/envs/index.html"):
        assert (tmp_path / "site" / page).is_file(), page
    cli = (tmp_path / "site" / "reference" / "cli" / "index.html").read_text()
    assert "usage: dpl-aug table1" in cli


def _run_python_blocks(path: Path, cwd: Path) -> tuple[list[str], str]:
    """Run every Python block of ``path``, in order, in one fresh interpreter in ``cwd``.

    The run ends with a line ``last: SUCCESS TASK_TIME`` read from ``info``, which the last
    block (SARNN at 2x through the MPC) leaves behind. Returns the blocks and the output.
    """
    blocks = re.findall(r"```python\n(.*?)```", path.read_text(), re.S)
    script = "\n".join(f"# block {i}\n{block}" for i, block in enumerate(blocks))
    script += '\nprint("last:", info["is_success"], round(float(info["task_time"]), 1))\n'
    done = subprocess.run(
        [sys.executable, "-c", script], cwd=cwd, capture_output=True, text=True,
        timeout=600, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    return blocks, done.stdout


def _check_the_sarnn_promise(blocks: list[str], stdout: str) -> None:
    """Check that the SARNN episode ended as the last block's comment says."""
    promised = re.search(
        r"policy\.last_enc_points  # True, ([0-9.]+)(?:-([0-9.]+))? s,", blocks[-1]
    )
    assert promised, "the SARNN snippet's last line says what it ends with"
    ended = re.search(r"^last: (True|False) ([0-9.]+)$", stdout, re.M)
    assert ended and ended.group(1) == "True", stdout
    # A closed-loop SARNN episode ends some ticks earlier or later with the CPU's kernels; the
    # range is what the machines it ran on gave, more than a second beyond it is another result.
    low = float(promised.group(1))
    high = float(promised.group(2) or low)
    assert low - 1.0 <= float(ended.group(2)) <= high + 1.0, (ended.group(2), low, high)


@pytest.mark.slow
def test_the_readme_snippets_run_as_written(tmp_path):
    """The README's quick start, every Python block in order, in one fresh interpreter."""
    blocks, stdout = _run_python_blocks(ROOT / "README.md", tmp_path)
    assert len(blocks) >= 2
    assert "SpeedSmoothingWrapper" in blocks[-1] and "SARNNPolicy" in blocks[-1]
    _check_the_sarnn_promise(blocks, stdout)


@pytest.mark.slow
def test_the_getting_started_snippets_run_as_written(tmp_path):
    """Getting started's Python blocks, in order, in one fresh interpreter.

    The dataset block reads ``out/data``: a two-episode dataset is written there first (in a
    scratch folder that is the working directory).
    """
    from dpl_aug_env.cli import main

    assert main(["demos", "--episodes", "2", "--max-steps", "5", "--keep", "all",
                 "--out", str(tmp_path / "out" / "data"), "--no-progress"]) == 0  # fmt: skip
    blocks, stdout = _run_python_blocks(ROOT / "docs" / "getting-started.md", tmp_path)
    assert len(blocks) >= 5
    assert "True 290 290" in stdout  # the runner snippet's printed line, as the page says
    _check_the_sarnn_promise(blocks, stdout)
