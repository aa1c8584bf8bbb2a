"""`python train.py trainer=gpu`: the config composes to a one-GPU trainer; the run itself needs
a GPU (skipped without one) and must fit the same Θ as the CPU run."""
import pytest
import torch

from .conftest import SMALL_TRAIN, compose_config


def test_gpu_trainer_config_composes():
    cfg = compose_config("train", ["trainer=gpu"])
    assert cfg.trainer.accelerator == "gpu" and cfg.trainer.devices == 1
    assert compose_config("train").trainer.accelerator == "cpu"      # the default stays


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_train_on_the_gpu_fits_the_cpu_model(tmp_path):
    from torchmanifold import TangentSpaceModel
    from torchmanifold.pipeline.train import run

    runs = {}
    for trainer in ("default", "gpu"):
        out = tmp_path / trainer
        summary = run(compose_config("train", SMALL_TRAIN + ["logger=none", f"trainer={trainer}"],
                                     output_dir=out))
        runs[trainer] = TangentSpaceModel.load(summary["checkpoint"])
    torch.testing.assert_close(runs["gpu"].theta, runs["default"].theta, atol=1e-7, rtol=1e-6)
