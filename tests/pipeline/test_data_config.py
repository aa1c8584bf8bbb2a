"""The data keys that say where the oracle's chunks run: data.workers, data.engine,
data.ray_address — composed, checked early, and passed to Skill.dataset."""
from __future__ import annotations

import pytest

from torchmanifold.pipeline import PipelineConfigError, run
from torchmanifold.pipeline.config import data_engine

from .conftest import compose_config


def test_defaults_run_in_this_process():
    cfg = compose_config("train")
    assert data_engine(cfg.data) == {"workers": 1, "engine": "local", "ray_address": None}
    cfg = compose_config("train", ["data.engine=ray", "data.ray_address=10.0.0.2:6379",
                                   "data.workers=4"])
    assert data_engine(cfg.data) == {"workers": 4, "engine": "ray",
                                     "ray_address": "10.0.0.2:6379"}


@pytest.mark.parametrize("override, key", [
    ("data.workers=0", "data.workers"), ("data.workers=two", "data.workers"),
    ("data.engine=dask", "data.engine"), ("data.ray_address=10.0.0.2:6379", "data.ray_address"),
])
def test_bad_data_keys_fail_before_any_work(tmp_path, override, key):
    cfg = compose_config("train", [override, "logger=none"], output_dir=tmp_path)
    with pytest.raises(PipelineConfigError, match=key):
        run(cfg)
    assert not (tmp_path / "checkpoints").exists()
