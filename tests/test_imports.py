"""The package's import graph: no cycle, and no library module imports the command line."""

import ast
from pathlib import Path

import dpl_aug_env

PACKAGE = Path(dpl_aug_env.__file__).parent
NAME = "dpl_aug_env"


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(path): path for path in PACKAGE.rglob("*.py")}


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """Every package module ``name`` imports, at the top or inside functions."""
    is_package = path.name == "__init__.py"
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")
                base = base if is_package else base[:-1]
                base = base[: len(base) - node.level + 1]
                module = ".".join([*base, node.module] if node.module else base)
            else:
                module = node.module or ""
            # ``from package import submodule`` imports the submodule (the package's own
            # ``__init__`` runs first either way, like for every import of its modules).
            submodules = [f"{module}.{alias.name}" for alias in node.names]
            targets = [t for t in submodules if t in modules]
            if len(targets) < len(submodules):
                targets.append(module)
        else:
            continue
        for target in targets:
            if target.startswith(NAME) and target in modules and target != name:
                out.add(target)
    return out


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def test_the_graph_is_read():
    graph = _graph()
    assert "dpl_aug_env.rollout" in graph["dpl_aug_env.evaluation"]
    assert "dpl_aug_env.cli.args" in graph["dpl_aug_env.cli.evaluation"]


def test_no_library_module_imports_the_cli():
    offenders = {
        name: sorted(t for t in targets if t.startswith(f"{NAME}.cli"))
        for name, targets in _graph().items()
        if not name.startswith(f"{NAME}.cli")
    }
    assert {k: v for k, v in offenders.items() if v} == {}


def test_the_import_graph_has_no_cycle():
    graph = _graph()
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    cycles: list[list[str]] = []

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for target in sorted(graph[node]):
            if state.get(target) == 1:
                cycles.append([*path[path.index(target) :], target])
            elif target not in state:
                visit(target, [*path, target])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert cycles == []


def test_smoothing_and_metrics_need_neither_gymnasium_nor_mujoco_nor_torch():
    import subprocess
    import sys

    code = (
        "import sys\n"
        "for name in ('gymnasium', 'mujoco', 'torch'):\n"
        "    sys.modules[name] = None  # importing them now raises ImportError\n"
        "import numpy as np\n"
        "from dpl_aug_env.metrics import motion_metrics\n"
        "from dpl_aug_env.smoothing import make_smoother\n"
        "s = make_smoother('mpc', 2)\n"
        "s.reset([0.0, 0.0])\n"
        "s.set_reference([[0.1, 0.2]], 0.05)\n"
        "rows = np.array([s.tick().position for _ in range(40)])\n"
        "m = motion_metrics(rows, 0.005)\n"
        "assert rows[-1][1] > rows[-1][0] > 0 and m.mean_abs_vel > 0\n"
        "print('ok')\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"
