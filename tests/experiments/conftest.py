"""Figures the experiments draw, kept for the tests to inspect what is on them."""
from pathlib import Path

import numpy as np
import pytest


@pytest.fixture
def drawn(monkeypatch) -> dict:
    """file name -> the matplotlib Figure an experiment saved (it is still written to disk)."""
    from torchmanifold.experiments import _common, manifold_metric

    figures = {}
    original = _common.save_figure

    def keep(fig, path):
        figures[Path(path).name] = fig
        return original(fig, path)

    monkeypatch.setattr(_common, "save_figure", keep)
    monkeypatch.setattr(manifold_metric, "save_figure", keep)   # imported by name there
    return figures


def points(line) -> np.ndarray:
    """(n, 2) or (n, 3) vertices of a 2-D or 3-D matplotlib line."""
    if hasattr(line, "get_data_3d"):
        return np.stack(line.get_data_3d(), 1).astype(float)
    return np.stack(line.get_data(), 1).astype(float)


def lines_by_label(ax) -> dict:
    """legend label -> line, for the labelled lines of an axes."""
    return {ln.get_label(): ln for ln in ax.get_lines() if not ln.get_label().startswith("_")}
