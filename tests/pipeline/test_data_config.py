"""The data keys that say where the oracle's chunks run: data.workers, data.engine,
data.ray_address — composed, checked early, and passed to Skill.dataset."""
from __future__ import annotations

import pytest
from hydra.errors import HydraException
from omegaconf import OmegaConf

from torchmanifold.pipeline import PipelineConfigError, run
from torchmanifold.pipeline.schema import DataConfig

from .conftest import compose_config


def _engine(cfg) -> dict:
    data = OmegaConf.to_object(cfg.data)
    assert isinstance(data, DataConfig)
    return data.engine_kwargs()


def test_defaults_run_in_this_process():
    cfg = compose_config("train")
    assert _engine(cfg) == {"workers": 1, "engine": "local", "ray_address": None}
    cfg = compose_config("train", ["data.engine=ray", "data.ray_address=10.0.0.2:6379",
                                   "data.workers=4"])
    assert _engine(cfg) == {"workers": 4, "engine": "ray", "ray_address": "10.0.0.2:6379"}


def test_a_wrong_type_fails_at_composition():
    with pytest.raises(HydraException) as info:
        compose_config("train", ["data.workers=two"])
    assert "data.workers" in str(info.value.__cause__)


@pytest.mark.parametrize("override, key", [
    ("data.workers=0", "data.workers"), ("data.engine=dask", "data.engine"),
    ("data.ray_address=10.0.0.2:6379", "data.ray_address"),
])
def test_bad_data_keys_fail_before_any_work(tmp_path, override, key):
    cfg = compose_config("train", [override, "logger=none"], output_dir=tmp_path)
    with pytest.raises(PipelineConfigError, match=key):
        run(cfg)
    assert not (tmp_path / "checkpoints").exists()
