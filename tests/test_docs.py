"""The documentation site's structure: every public name is in the API reference, every page of
the navigation exists, the examples and pages use the public API, one version source.

The site itself is built by ``mkdocs build --strict`` in CI (``.ci/run``); these checks need no
MkDocs and run in the fast tier.
"""
import ast
import re
from pathlib import Path

import pytest
import yaml

import torchmanifold as tm

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"
REFERENCE = DOCS / "reference"

# ``::: torchmanifold.Name`` at the start of a line (mkdocstrings' autodoc syntax)
AUTODOC = re.compile(r"^:::\s+(torchmanifold(?:\.[A-Za-z_][A-Za-z0-9_]*)+)\s*$", re.M)


def rendered_names() -> list[str]:
    """The dotted names the reference pages render, in page order (duplicates kept)."""
    names = []
    for page in sorted(REFERENCE.glob("*.md")):
        names += AUTODOC.findall(page.read_text())
    return names


def nav_pages(node) -> list[str]:
    """The page paths of mkdocs.yml's nav, depth first."""
    if isinstance(node, str):
        return [node]
    if isinstance(node, list):
        return [p for item in node for p in nav_pages(item)]
    if isinstance(node, dict):
        return [p for value in node.values() for p in nav_pages(value)]
    raise TypeError(f"nav entry {node!r}")


def mkdocs_config() -> dict:
    return yaml.safe_load((REPO / "mkdocs.yml").read_text())


def test_reference_renders_every_public_name_once():
    names = rendered_names()
    top = [n.split(".", 1)[1] for n in names
           if n.count(".") == 1 and n != "torchmanifold.experiments"]
    assert len(top) == len(set(top)), sorted(n for n in set(top) if top.count(n) > 1)
    missing = sorted(set(tm.__all__) - set(top))
    unknown = sorted(set(top) - set(tm.__all__))
    assert not missing, f"public names without a reference entry: {missing}"
    assert not unknown, f"reference entries that are not in torchmanifold.__all__: {unknown}"


def test_reference_uses_top_level_names_or_the_experiments():
    """A module path would break when modules move; only the documented experiments subpackage
    and the building blocks' subpackages (their exported names) are rendered by their path."""
    import importlib

    for name in rendered_names():
        if name.count(".") > 1 or name == "torchmanifold.experiments":
            package, _, leaf = name.rpartition(".")
            if name.startswith("torchmanifold.experiments"):
                continue
            assert package in PUBLIC_SUBPACKAGES, name
            assert leaf in importlib.import_module(package).__all__, name


def test_examples_import_only_names_the_reference_renders():
    rendered = set(rendered_names())
    for path in sorted((REPO / "examples").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module in PUBLIC_SUBPACKAGES \
                    and node.module != "torchmanifold.experiments":
                for alias in node.names:
                    assert f"{node.module}.{alias.name}" in rendered, (path.name, alias.name)


def test_reference_experiments_exist():
    import importlib

    for name in rendered_names():
        if not name.startswith("torchmanifold.experiments"):
            continue
        parts = name.split(".")
        for cut in range(len(parts), 1, -1):
            try:
                obj = importlib.import_module(".".join(parts[:cut]))
            except ImportError:
                continue
            for attr in parts[cut:]:
                obj = getattr(obj, attr)
            break
        else:
            pytest.fail(f"{name} does not import")


def test_experiment_entry_points_are_referenced():
    """Each experiment module runnable as ``python -m torchmanifold.experiments.<name>`` is on
    the experiments reference page."""
    page = (REFERENCE / "experiments.md").read_text()
    modules = sorted(p.stem for p in (REPO / "torchmanifold" / "experiments").glob("*.py")
                     if not p.stem.startswith("_"))
    for name in modules:
        assert f"::: torchmanifold.experiments.{name}\n" in page, name


def test_every_nav_page_exists_and_every_page_is_in_the_nav():
    config = mkdocs_config()
    pages = nav_pages(config["nav"])
    assert len(pages) == len(set(pages))
    for page in pages:
        assert (DOCS / page).is_file(), page
    on_disk = {str(p.relative_to(DOCS)) for p in DOCS.rglob("*.md")}
    assert on_disk == set(pages), sorted(on_disk ^ set(pages))


def test_reading_order_of_the_nav():
    titles = [next(iter(item)) for item in mkdocs_config()["nav"]]
    assert titles == ["Home", "Getting started", "Concepts", "Your own robot", "Library tour",
                      "3-D viewer", "API reference", "Reproductions", "Benchmarks", "Design choices",
                      "Architecture"]


def test_benchmarks_page_is_rendered_by_the_hook():
    config = mkdocs_config()
    assert "bench/render.py" in config["hooks"]
    hook = ast.parse((REPO / "bench" / "render.py").read_text())
    assert "on_page_markdown" in {n.name for n in hook.body if isinstance(n, ast.FunctionDef)}
    page = (DOCS / "benchmarks.md").read_text()
    assert page.count("<!-- bench-results -->") == 1


def test_snippets_name_existing_files():
    """``--8<-- "path"`` includes (pymdownx.snippets, paths from the repository root)."""
    found = []
    for page in DOCS.rglob("*.md"):
        for path in re.findall(r'^--8<-- "([^"]+)"$', page.read_text(), flags=re.M):
            found.append(path)
            assert (REPO / path).is_file(), (page.name, path)
    assert "examples/library_tour.py" in found


def test_pages_link_images_that_exist():
    for page in DOCS.rglob("*.md"):
        for target in re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", page.read_text(), flags=re.S):
            assert (page.parent / target).is_file(), (page.name, target)
    for target in re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", (REPO / "README.md").read_text(),
                             flags=re.S):
        assert (REPO / target).is_file(), target


def test_readme_is_short():
    assert len((REPO / "README.md").read_text().splitlines()) <= 250


# Internal imports the examples still need: names with no public home yet (each should become
# a top-level or documented subpackage name, and leave this list). A new one fails the test.
INTERNAL_IMPORTS: set = set()
# documented subpackages (docs/reference/building-blocks.md) whose exported names examples may
# import
PUBLIC_SUBPACKAGES = {"torchmanifold.experiments", "torchmanifold.manifold",
                      "torchmanifold.manifold.lightning", "torchmanifold.pipeline"}


def test_examples_use_the_public_api():
    found = set()
    for path in sorted((REPO / "examples").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("torchmanifold"):
                if node.module == "torchmanifold":
                    continue
                for alias in node.names:
                    if node.module in PUBLIC_SUBPACKAGES:
                        import importlib

                        assert alias.name in importlib.import_module(node.module).__all__
                        continue
                    found.add((path.name, node.module, alias.name))
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    assert alias.name == "torchmanifold" or not alias.name.startswith(
                        "torchmanifold."), (path.name, alias.name)
    assert found <= INTERNAL_IMPORTS, sorted(found - INTERNAL_IMPORTS)


def test_pages_use_the_public_api():
    """Code on the pages imports only ``torchmanifold`` (the examples they include are checked
    above), its experiments and its optional viewer (``torchmanifold.viz``)."""
    for page in [REPO / "README.md", *DOCS.rglob("*.md")]:
        for line in page.read_text().splitlines():
            assert not re.match(r"\s*(from|import) torchmanifold\.(?!experiments|viz\b)", line), (
                page.name, line)


def test_one_version_source():
    from setuptools.config.pyprojecttoml import read_configuration

    import tomllib

    project = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert "version" not in project["project"]
    assert project["project"]["dynamic"] == ["version"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {
        "attr": "torchmanifold.__version__"}
    resolved = read_configuration(REPO / "pyproject.toml", expand=True)["project"]["version"]
    assert resolved == tm.__version__
    changelog = (REPO / "CHANGELOG.md").read_text()
    assert "## [Unreleased]" in changelog
    assert f"## [{tm.__version__}]" in changelog


def test_docs_extra_and_ci_build():
    import tomllib

    extras = tomllib.loads((REPO / "pyproject.toml").read_text())["project"][
        "optional-dependencies"]
    names = {re.split(r"[<>=\[]", r)[0] for r in extras["docs"]}
    assert {"mkdocs", "mkdocs-material", "mkdocstrings", "mkdocstrings-python"} <= names
    ci = (REPO / ".ci" / "run").read_text()
    assert re.search(r'pip install -q -e "\.\[[a-z,]*docs[a-z,]*\]"', ci)
    assert "mkdocs build --strict" in ci
    # both test tiers run, before the site is built
    assert ci.index("python -m pytest -q\n") < ci.index("python -m pytest -q -m integration")
    assert ci.index("python -m pytest -q -m integration") < ci.index("mkdocs build")


def test_own_robot_page_documents_every_key_of_the_config_schemas():
    """Every key of the robot, skill, training and planning schemas (the dataclasses the configs
    are validated by) appears on the *Your own robot* page, so the page cannot go stale."""
    from torchmanifold.pipeline.plan_schema import PlanConfig
    from torchmanifold.skills.schema import schema_table

    page = (DOCS / "own-robot.md").read_text()
    documented = set(re.findall(r"`([A-Za-z_][\w.]*)`", page))
    skip = ("task_name", "trainer", "logger", "obstacle.", "obstacles.", "robot.", "skill.")
    keys = [key for key, *_ in schema_table(PlanConfig)]
    blocks = {k.rsplit(".", 1)[0] for k in keys if "." in k}
    missing = []
    for key in keys:
        leaf = key.split(".")[-1]
        if key.startswith(skip) or leaf.startswith("_") or key in blocks:
            continue
        # nested fields (model.module.x) and the geodesic settings' list may name the leaf only
        by_leaf = key.count(".") > 1 or key.startswith("geodesic.")
        if key not in documented and not (by_leaf and leaf in documented):
            missing.append(key)
    for key, *_ in schema_table(PlanConfig):
        if key.startswith(("robot.", "skill.")) and not key.endswith(("urdf_path", "urdf_sha256")):
            if key.split(".")[-1] not in documented:
                missing.append(key)
    assert not missing, f"keys of the config schemas missing from docs/own-robot.md: {missing}"
