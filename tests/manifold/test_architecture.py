"""The fitting package's structure: imports flow one way, every module imports on its own, and
the solver registry is the one dispatch of fit_manifold and the pipeline."""
import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import torchmanifold as tm
from torchmanifold.manifold import fit as fit_module
from torchmanifold.manifold.fit import prepare_fit
from torchmanifold.manifold.problem import FitHistory, FitSettings
from torchmanifold.manifold.solvers import SOLVERS, als, get_solver, register_solver

PACKAGE = Path(tm.__file__).resolve().parent
MANIFOLD = PACKAGE / "manifold"


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """The torchmanifold.manifold modules a file imports, at any level of the file (function-
    level imports included)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            subs = [f"{mod}.{a.name}" for a in node.names if f"{mod}.{a.name}" in MODULES]
            # ``from . import x`` imports the submodule x, not the package's own __init__
            targets = subs if len(subs) == len(node.names) else [mod] + subs
        elif isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        else:
            continue
        for t in targets:
            if t.startswith("torchmanifold.manifold") and t in MODULES and t != name:
                out.add(t)
    return out


FILES = sorted(MANIFOLD.rglob("*.py"))
MODULES = {_module_name(p) for p in FILES}


def test_manifold_imports_are_acyclic():
    graph = {_module_name(p): _imports(p) for p in FILES}
    # the package __init__ files re-export; the modules below them must not import them back
    for name, deps in graph.items():
        if not name.endswith("manifold"):
            assert "torchmanifold.manifold" not in deps, f"{name} imports the package"
    order, state = [], {}

    def visit(node, stack):
        if state.get(node) == "done":
            return
        assert state.get(node) != "open", "import cycle: " + " -> ".join(stack + [node])
        state[node] = "open"
        for dep in sorted(graph.get(node, ())):
            if dep != "torchmanifold.manifold":
                visit(dep, stack + [node])
        state[node] = "done"
        order.append(node)

    for node in sorted(graph):
        visit(node, [])
    # the flow the design names: objective -> problem -> solvers -> dimension -> fit -> lightning
    pos = {n: i for i, n in enumerate(order)}
    chain = ["objective", "problem", "solvers.als", "dimension", "fit"]
    for a, b in zip(chain, chain[1:]):
        assert pos[f"torchmanifold.manifold.{a}"] < pos[f"torchmanifold.manifold.{b}"], (a, b)
    for name in (n for n in graph if n.startswith("torchmanifold.manifold.lightning")):
        assert "torchmanifold.manifold.fit" not in graph[name], name
    assert "torchmanifold.manifold.dimension" not in graph["torchmanifold.manifold.solvers.als"]


@pytest.mark.integration
def test_each_module_imports_alone():
    # one interpreter; torchmanifold's modules are forgotten before each import, so each one is
    # imported first, as a user importing only it would
    code = f"""
import importlib, sys
import torch, lightning
for name in {sorted(MODULES)!r}:
    for key in [k for k in sys.modules if k.startswith("torchmanifold")]:
        del sys.modules[key]
    importlib.import_module(name)
print("ok")
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == "ok"


def test_sklearn_and_lightning_are_not_imported_by_fitting():
    code = ("import sys, torchmanifold.manifold.fit; "
            "print('sklearn' in sys.modules, 'lightning' in sys.modules)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split() == ["False", "False"]


# ---------------------------------------------------------------------- the registry
def _plane(n=80):
    g = torch.Generator().manual_seed(0)
    xy = torch.rand(n, 2, generator=g, dtype=torch.float64)
    return torch.cat([xy, (0.3 * xy[:, 0] - 0.2 * xy[:, 1])[:, None]], 1)


def test_registry_names_and_unknown_solver():
    assert SOLVERS["als"] is als.fit and get_solver("autograd") is SOLVERS["autograd"]
    with pytest.raises(ValueError, match=r"solver: expected one of \('als', 'autograd'"):
        get_solver("lbfgs")
    with pytest.raises(ValueError, match="already registered"):
        register_solver("als", als.fit)
    with pytest.raises(ValueError, match="callable"):
        register_solver("mine", 3)


def test_a_registered_solver_is_used_by_fit_manifold():
    """A user's solver (ALS capped at one iteration, keeping restart 1) runs on the problem
    fit_manifold prepared, and its Θ and history become the model's."""
    seen = {}

    def one_step(problem, settings):
        seen["theta0"] = problem.theta0.clone()
        theta, history = als.iterate(problem.objective, problem.theta0,
                                     FitSettings(**{**vars(settings), "max_iter": 1}))
        return theta, FitHistory(objective=history.objective, best=1, iterations=1,
                                 error=history.error)

    register_solver("one_step", one_step)
    try:
        x = _plane()
        model = tm.fit_manifold(x, d=2, num_kernels=5, solver="one_step", seed=0)
        problem = prepare_fit(x, FitSettings(d=2, num_kernels=5, solver="one_step", seed=0))
        torch.testing.assert_close(seen["theta0"], problem.theta0, rtol=0, atol=0)
        theta, _ = als.iterate(problem.objective, problem.theta0,
                               FitSettings(d=2, num_kernels=5, max_iter=1))
        torch.testing.assert_close(model.theta, theta[1], rtol=0, atol=0)
        assert model.meta["fit"]["iterations"] == 1 and model.meta["fit"]["best"] == 1
        assert model.meta["settings"]["solver"] == "one_step"
    finally:
        del SOLVERS["one_step"]


def test_prepare_fit_builds_in_float64_and_checks_its_graph():
    x = _plane().float()
    problem = prepare_fit(x, FitSettings(d=2, num_kernels=5, restarts=2))
    assert problem.states.dtype == torch.float64 and problem.dtype == torch.float32
    assert problem.theta0.shape == (2, 3, 2, 5) and problem.theta0.dtype == torch.float64
    assert problem.objective.features.dtype == torch.float64
    assert problem.objective.num_edges == problem.graph.edges.shape[0]
    model = problem.model(problem.theta0[0])
    assert model.theta.dtype == torch.float32 and model.d == 2
    assert model.mean_edge_length == problem.graph.mean_length
    other = prepare_fit(_plane(50), FitSettings(d=2, num_kernels=5)).graph
    with pytest.raises(ValueError, match="graph: expected a NeighbourGraph of the 80 states"):
        prepare_fit(x, FitSettings(d=2, num_kernels=5), graph=other)


def test_fit_module_reexports_what_callers_use():
    for name in ("FitSettings", "FitHistory", "SOLVERS", "INITS", "check_sizes", "prepare_graph",
                 "init_features", "initial_theta", "register_solver", "prepare_fit"):
        assert hasattr(fit_module, name), name
    assert importlib.import_module("torchmanifold.manifold").prepare_fit is prepare_fit
