"""The house rules of the source tree, checked: who may import whom, no import cycles, files of one sitting.

Imports are read with `ast` from every module, at module level and inside functions alike, so a cycle
hidden in a function-level import is found too.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("agents", "envs", "experiment")
MAX_LINES = 350


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def sources() -> dict[str, Path]:
    found = {module_name(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}
    found["train"] = ROOT / "train.py"
    return found


def imports_of(path: Path, modules: set[str]) -> set[str]:
    """The project's modules that `path` imports anywhere in its code (`from a import b` is a.b if that is
    a module, else a)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for alias in node.names:
                sub = f"{node.module}.{alias.name}"
                found.add(sub if sub in modules else node.module)
    return {name for name in found if name in modules}


def graph() -> dict[str, set[str]]:
    mods = sources()
    return {name: imports_of(path, set(mods)) - {name} for name, path in mods.items()}


def test_the_graph_is_read() -> None:
    g = graph()
    assert "agents.deep.actor_critic" in g["agents.registry"] or "agents.base" in g["agents.registry"]
    assert "experiment.cli" in g["train"]
    assert "agents.deep.networks" in g["agents.deep.dqn"]


def test_no_import_cycles() -> None:
    g = graph()
    done: set[str] = set()

    def visit(node: str, path: list[str]) -> None:
        if node in path:
            cycle = [*path[path.index(node) :], node]
            pytest.fail("import cycle: " + " -> ".join(cycle))
        if node in done:
            return
        for nxt in sorted(g[node]):
            visit(nxt, [*path, node])
        done.add(node)

    for name in sorted(g):
        visit(name, [])


@pytest.mark.parametrize(
    ("importer", "forbidden"),
    [
        ("agents", "experiment"),  # the harness imports the agents, never the other way round
        ("envs", "agents"),
        ("envs", "experiment"),
        ("agents.tabular", "agents.deep"),  # tabular and deep share only the small base
        ("agents.deep", "agents.tabular"),
    ],
)
def test_imports_go_one_way(importer: str, forbidden: str) -> None:
    for name, deps in graph().items():
        if name == importer or name.startswith(importer + "."):
            bad = sorted(d for d in deps if d == forbidden or d.startswith(forbidden + "."))
            assert not bad, f"{name} imports {bad}"


def test_tabular_agents_never_import_tensorflow() -> None:
    for name, path in sources().items():
        if name.startswith(("agents.tabular", "envs")) or name in ("agents.base", "agents.registry"):
            tree = ast.parse(path.read_text())
            for node in ast.walk(tree):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
                names += [node.module] if isinstance(node, ast.ImportFrom) and node.module else []
                assert not any(n.split(".")[0] in ("tensorflow", "keras") for n in names), name


def test_tabular_work_loads_neither_tensorflow_nor_keras() -> None:
    """The rule above at run time, where a module the tabular agents import (saving, config, replay...)
    pulling TensorFlow in would show: every tabular agent trained, saved, loaded and evaluated in a fresh
    process (train.py's side: tests/test_event_files.py)."""
    code = (
        "import sys, tempfile\n"
        "from agents import evaluate, load_agent, make_agent\n"
        "from agents.registry import AGENTS, is_tabular\n"
        "for name in [n for n in AGENTS if is_tabular(n)]:\n"
        "    agent = make_agent(name, 'RobotMaze-v0', seed=0).learn(500)\n"
        "    with tempfile.TemporaryDirectory() as folder:\n"
        "        agent.save(folder)\n"
        "        evaluate(load_agent(folder), agent.env, 2)\n"
        "print(sorted(m for m in ('tensorflow', 'keras') if m in sys.modules))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == "[]"


def test_source_files_read_in_one_sitting() -> None:
    """The packages, train.py, and the tests and bench scripts too: they are read as often."""
    files = [*sources().values(), *(ROOT / "tests").rglob("*.py"), *(ROOT / "bench").rglob("*.py")]
    long = {str(p.relative_to(ROOT)): n for p in files if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, f"files over {MAX_LINES} lines: {long}"
