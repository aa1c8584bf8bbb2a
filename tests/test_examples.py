"""The examples run, and the README shows them as they are.

Each example runs in a fresh interpreter in a temporary working directory with a temporary
dataset cache, so whatever it writes (model.pt, the oracle's data) stays out of the repository.
"""
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"


def run_example(name: str, tmp_path: Path) -> str:
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
               MPLBACKEND="Agg", TORCHMANIFOLD_DATA=str(tmp_path / "data"))
    proc = subprocess.run([sys.executable, str(EXAMPLES / name)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return proc.stdout


def readme_blocks(language: str) -> list[str]:
    text = (REPO / "README.md").read_text()
    return re.findall(rf"^```{language}\n(.*?)^```$", text, flags=re.S | re.M)


def test_library_tour_page_shows_the_example():
    """The tour lives on the documentation site, which includes the file itself (a snippet), so
    the page cannot drift from what the tests run."""
    page = (REPO / "docs" / "library-tour.md").read_text()
    assert '--8<-- "examples/library_tour.py"' in page
    assert '--8<-- "examples/own_lightning_module.py"' in page


def test_every_readme_python_block_is_an_example():
    examples = {p.read_text() for p in EXAMPLES.glob("*.py")}
    blocks = readme_blocks("python")
    assert blocks and all(b in examples for b in blocks)


def test_quickstart_is_one_block_of_the_two_commands():
    text = (REPO / "README.md").read_text()
    section = text.split("## Quickstart\n", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"^```(\w*)\n(.*?)^```$", section, flags=re.S | re.M)
    assert blocks == [("bash", 'pip install -e ".[dev]" && python train.py\npython -m pytest -q\n')]
    # the CPU-torch advice comes before the install command
    assert section.index("pip install torch==2.13.0") < section.index("```bash")


def test_quickstart(tmp_path):
    """The README's Python example (examples/quickstart.py)."""
    out = run_example("quickstart.py", tmp_path)
    assert "path (4, 20, 3) converged True" in out
    assert "--8<-- \"examples/quickstart.py\"" in (REPO / "docs" / "getting-started.md").read_text()


@pytest.mark.integration
def test_library_tour(tmp_path):
    out = run_example("library_tour.py", tmp_path)
    lines = {line.split(" ", 1)[0]: line for line in out.splitlines()}
    assert "converged tensor([True, True, True, True])" in lines["lengths"]
    assert lines["cleared"].startswith("cleared tensor([True]) tensor([True])")
    assert "rollout reached tensor([True, True, True, True])" in lines["rollout"]
    assert (tmp_path / "model.pt").is_file()                 # written where it ran


@pytest.mark.integration
def test_own_robot(tmp_path):
    out = run_example("own_robot.py", tmp_path)
    assert "path (1, 20, 4) converged True" in out
    assert "same cost True" in out
    assert any((tmp_path / "data").iterdir())                # a robot not shipped: cached here


@pytest.mark.integration
def test_own_lightning_module(tmp_path):
    """A user's own LightningModule holding a TangentSpaceModel, fitted by the library's
    AutogradFitModule under a standard Trainer with a logger and a checkpoint callback."""
    out = run_example("own_lightning_module.py", tmp_path)
    lines = {line.split(" ", 1)[0]: line for line in out.splitlines()}
    assert "converged True" in lines["fit"]
    assert float(lines["fit"].rsplit(" ", 1)[1]) <= 1e-3          # its stationarity <= tol
    assert float(lines["heldout"].split()[1]) < 1e-4
    assert lines["restored"] == "restored True"
    assert (tmp_path / "model.pt").is_file() and any((tmp_path / "checkpoints").iterdir())
    assert list((tmp_path / "logs").rglob("metrics.csv"))        # the user's logger saw epochs


def test_examples_write_nothing_into_the_repository():
    proc = subprocess.run(["git", "status", "--porcelain", "--untracked-files=all", "--",
                           "examples", "model.pt"], cwd=REPO, capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.skip("not a git checkout")
    assert [line for line in proc.stdout.splitlines() if not line.endswith(".py")] == []
