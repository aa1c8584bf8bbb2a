"""What the entry points load: ``import torchmanifold`` and the planning pipeline leave the heavy
packages (Lightning, TensorBoard, matplotlib, scikit-learn, SciPy, pytorch-kinematics, Hydra)
unimported until they are used; ``plan.py`` from a checkpoint runs without Lightning and its
TensorBoard files (:class:`TensorBoardWriter`) hold what Lightning's logger would write; the
reach probe runs only when the oracle will."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import torch

from torchmanifold.pipeline.tensorboard import TensorBoardWriter, instantiate_loggers

from .conftest import REPO, compose_config

HEAVY = ("lightning", "torchmetrics", "torch._dynamo", "tensorboard", "torch.utils.tensorboard",
         "matplotlib", "sklearn", "scipy", "pytorch_kinematics", "hydra")


def _loaded_after(code: str) -> list[str]:
    """The :data:`HEAVY` modules imported after running ``code`` in a fresh interpreter."""
    script = (f"import sys\n{code}\nimport json\n"
              f"print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))")
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         cwd=REPO, env=env, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def test_import_torchmanifold_loads_no_heavy_package():
    assert _loaded_after("import torchmanifold as tm; tm.fit_manifold, tm.geodesic") == []


def test_pipeline_imports_stay_light():
    # the package and the planning step: no Lightning (plan.py needs it only to train first)
    loaded = _loaded_after("import torchmanifold.pipeline; from torchmanifold.pipeline import "
                           "PipelineConfigError; import torchmanifold.pipeline.plan")
    assert set(loaded) <= {"hydra"}, loaded


def test_plan_from_a_checkpoint_runs_without_lightning(arm3_checkpoint, tmp_path):
    out = tmp_path / "plan"
    code = ("from tests.pipeline.conftest import compose_config\n"
            "from torchmanifold.pipeline.plan import run\n"
            f"run(compose_config('plan', ['checkpoint={arm3_checkpoint}', 'queries.n=3', "
            f"'num_points=8'], output_dir={str(out)!r}))")
    loaded = _loaded_after(code)
    assert not {"lightning", "torchmetrics", "torch._dynamo", "sklearn"} & set(loaded), loaded
    # its TensorBoard files: the scalars, the figure, the summary text and the hparams
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(out / "tensorboard"))
    acc.Reload()
    assert "eval/length_mean" in acc.Tags()["scalars"] and "geodesics" in acc.Tags()["images"]
    image = acc.Images("geodesics")[0]
    assert image.width > 100 and image.height > 100
    assert set(acc.PluginTagToContent("hparams")) == {
        "_hparams_/experiment", "_hparams_/session_start_info", "_hparams_/session_end_info"}
    assert "queries" in (out / "tensorboard" / "hparams.yaml").read_text()


def test_tensorboard_writer_log_dir_and_hparams(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.plugins.hparams import plugin_data_pb2

    # the directory conventions of Lightning's TensorBoardLogger
    assert TensorBoardWriter(tmp_path, name="tb", version="").log_dir == str(tmp_path / "tb") + "/"
    assert TensorBoardWriter(tmp_path, name="tb", version=3).log_dir == str(tmp_path / "tb"
                                                                            / "version_3")
    (tmp_path / "tb" / "version_4").mkdir(parents=True)
    assert TensorBoardWriter(tmp_path, name="tb").log_dir == str(tmp_path / "tb" / "version_5")
    w = TensorBoardWriter(tmp_path, name="run", version="")
    w.log_hyperparams({"model": {"d": 3, "dims": [1, 2]}, "name": "x", "none": None},
                      metrics={"hp/error": 0.25})
    w.log_metrics({"eval/error": torch.tensor(0.5)}, step=2)
    w.finalize()
    acc = EventAccumulator(w.log_dir)
    acc.Reload()
    assert acc.Scalars("hp/error")[0].value == 0.25
    assert (acc.Scalars("eval/error")[0].step, acc.Scalars("eval/error")[0].value) == (2, 0.5)
    start = plugin_data_pb2.HParamsPluginData.FromString(
        acc.PluginTagToContent("hparams")["_hparams_/session_start_info"]).session_start_info
    assert start.hparams["model/d"].number_value == 3
    assert start.hparams["model/dims"].string_value == "[1, 2]"
    assert start.hparams["name"].string_value == "x"
    assert start.hparams["none"].string_value == "None"


def test_instantiate_loggers_maps_the_tensorboard_logger(tmp_path):
    cfg = compose_config("plan", output_dir=tmp_path)
    loggers = instantiate_loggers(cfg.logger)
    assert [type(lg) for lg in loggers] == [TensorBoardWriter]
    assert loggers[0].log_dir == str(tmp_path / "tensorboard") + "/"
    assert instantiate_loggers(compose_config("plan", ["logger=none"]).logger) == []


@pytest.mark.parametrize("cached", [True, False])
def test_reach_probe_only_when_the_oracle_runs(tmp_path, monkeypatch, cached):
    """A cached dataset needs no probe; more points than the cache holds (or refresh) do.
    (Seed 5: no shipped file holds that stream.)"""
    import torchmanifold.pipeline.train as train
    from torchmanifold.pipeline.config import data_cached, resolve

    cfg = compose_config("train", ["data.n=40", "data.seed=5", f"data.cache_dir={tmp_path}",
                                   "data.progress=false", "robot=arm3", "skill=arm3_weighted"],
                         output_dir=tmp_path / "out")
    skill = resolve(cfg, check_reach=False).skill
    if cached:
        skill.dataset(40, seed=5, cache_dir=tmp_path, progress=False)
    assert data_cached(skill, 40, 5, tmp_path) is cached
    assert not data_cached(skill, 10_000, 5, tmp_path)
    calls = []
    monkeypatch.setattr(train, "check_reachable", lambda *a: calls.append(a))
    train.prepare(cfg)
    assert len(calls) == (0 if cached else 1)
    cfg.data.refresh = True
    train.prepare(cfg)
    assert len(calls) == (1 if cached else 2)
