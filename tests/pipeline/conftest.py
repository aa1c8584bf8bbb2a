import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import torch  # noqa: E402

torch.set_num_threads(1)

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402
from hydra import compose, initialize_config_dir  # noqa: E402
from omegaconf import open_dict  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
CONFIGS = REPO / "configs"

# a small, fast training run of arm3_min_norm (the grid's oracle solutions ship in data/shipped;
# the cache dir is the session's temporary $TORCHMANIFOLD_DATA, see tests/conftest.py)
SMALL_TRAIN = ["data.n=60", "model.max_iter=30", "data.progress=false", "callbacks=none"]


def compose_config(name: str, overrides=(), output_dir=None):
    """Compose configs/<name>.yaml as Hydra would, with paths.output_dir set (no Hydra run)."""
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        cfg = compose(name, overrides=list(overrides))
    if output_dir is not None:
        with open_dict(cfg):
            cfg.paths.output_dir = str(output_dir)
    return cfg


@pytest.fixture(scope="session")
def arm3_checkpoint(tmp_path_factory) -> Path:
    """A small arm3_min_norm model trained by the train pipeline: its checkpoints/model.pt."""
    from torchmanifold.pipeline.train import run

    out = tmp_path_factory.mktemp("arm3_model")
    summary = run(compose_config("train", SMALL_TRAIN + ["logger=none"], output_dir=out))
    return Path(summary["checkpoint"])
