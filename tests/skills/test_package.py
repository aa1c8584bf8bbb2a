"""The package's structure: no import cycle among torchmanifold's modules, and the shipped skills
(YAML package data) load from an installed wheel outside the repository."""
from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PACKAGE = REPO / "torchmanifold"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _resolve(module: str, is_package: bool, level: int, target: str | None) -> str:
    """The absolute name of a ``from <level dots><target> import ...``."""
    if level == 0:
        return target or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[:len(base) - (level - 1)]
    return ".".join(base + ([target] if target else []))


def import_graph() -> dict[str, set[str]]:
    """Module -> the torchmanifold modules it imports at module level (not inside functions,
    not under ``if TYPE_CHECKING``); ``from pkg import name`` counts ``pkg.name`` when that is a
    module, else ``pkg``."""
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        is_package = path.name == "__init__.py"
        deps: set[str] = set()
        tree = ast.parse(path.read_text(), filename=str(path))
        body = list(tree.body)
        while body:
            node = body.pop(0)
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
                continue
            if isinstance(node, (ast.If, ast.Try)):
                body.extend(node.body + node.orelse + getattr(node, "finalbody", [])
                            + [n for h in getattr(node, "handlers", []) for n in h.body])
                continue
            if isinstance(node, ast.Import):
                deps.update(a.name for a in node.names if a.name.startswith("torchmanifold"))
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(name, is_package, node.level, node.module)
                if not base.startswith("torchmanifold"):
                    continue
                for alias in node.names:
                    sub = f"{base}.{alias.name}"
                    deps.add(sub if sub in modules else base)
        # importing a.b.c runs a/__init__ and a/b/__init__ first
        expanded = set()
        for dep in deps:
            parts = dep.split(".")
            expanded.update(".".join(parts[:i]) for i in range(1, len(parts) + 1))
        graph[name] = {d for d in expanded if d in modules and d != name
                       and not name.startswith(d + ".")}
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for dep in sorted(graph.get(node, ())):
            if state.get(dep) == 1:
                return stack[stack.index(dep):] + [dep]
            if dep not in state:
                found = visit(dep)
                if found:
                    return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_import_graph_finds_planted_cycles():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    graph = import_graph()
    assert "torchmanifold.skills.config" in graph["torchmanifold.skills.registry"]
    assert "torchmanifold.skills.schema" in graph["torchmanifold.skills.config"]


def test_no_import_cycle_in_the_package():
    cycle = _cycle(import_graph())
    assert cycle is None, " -> ".join(cycle)


def _wheel(tmp_path: Path) -> Path:
    """Build the wheel from a copy of the sources (setuptools writes build/ beside them)."""
    src, out = tmp_path / "src", tmp_path / "wheel"
    shutil.copytree(PACKAGE, src / "torchmanifold",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, src / name)
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                           "--no-build-isolation", "-w", str(out), str(src)],
                          capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return next(out.glob("torchmanifold-*.whl"))


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    return _wheel(tmp_path_factory.mktemp("build"))


def test_wheel_ships_the_skill_yamls_and_urdfs(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for skill in (PACKAGE / "configs" / "skill").glob("*.yaml"):
        assert f"torchmanifold/configs/skill/{skill.name}" in names
    assert "torchmanifold/configs/__init__.py" in names
    for urdf in ("arm3", "kuka_lwr"):
        assert f"torchmanifold/robots/urdf/{urdf}.urdf" in names


@pytest.mark.integration
def test_load_skill_from_an_installed_wheel_outside_the_repo(wheel, tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)],
                   check=True, timeout=300)
    python = venv / "bin" / "python"
    # the dependencies (torch, omegaconf, ...) from this interpreter's site-packages, as plain
    # paths: their .pth files (an editable torchmanifold among them) are not read
    site_dir = next((venv / "lib").glob("python3*/site-packages"))
    (site_dir / "_deps.pth").write_text("\n".join(
        p for p in sys.path if p.endswith("site-packages") and Path(p).is_dir()) + "\n")
    proc = subprocess.run([str(python), "-m", "pip", "install", "--no-deps", "--no-index",
                           "--ignore-installed",
                           str(wheel)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    code = ("import torchmanifold as tm, sys; "
            f"assert tm.__file__.startswith({str(venv)!r}), tm.__file__; "
            "s = tm.load_skill('kuka_tray'); "
            "print(s.name, s.dim, s.task_dim, s.version, sorted(tm.available_skills()))")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    run_dir = tmp_path / "elsewhere"
    run_dir.mkdir()
    proc = subprocess.run([str(python), "-c", code], capture_output=True, text=True,
                          timeout=300, cwd=run_dir, env={**env, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.split()[:4] == ["kuka_tray", "7", "3", "3"]
