import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import torch  # noqa: E402

torch.set_num_threads(1)

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402
from hydra import compose, initialize_config_dir  # noqa: E402
from omegaconf import open_dict  # noqa: E402

import torchmanifold.pipeline.store  # noqa: E402,F401  (registers the structured configs)

REPO = Path(__file__).resolve().parents[2]
CONFIGS = REPO / "configs"

# a small, fast training run of arm3_min_norm (the grid's oracle solutions ship in data/shipped;
# the cache dir is the session's temporary $TORCHMANIFOLD_DATA, see tests/conftest.py)
SMALL_TRAIN = ["data.n=60", "model.max_iter=30", "data.progress=false", "callbacks=none"]


def compose_config(name: str, overrides=(), output_dir=None, config_dir=None):
    """Compose configs/<name>.yaml as Hydra would, with paths.output_dir set (no Hydra run).

    Hydra's runtime config (search path, choices, command-line overrides) is installed as
    ``HydraConfig`` like a real run does, so the pipeline sees which ``robot=``/``skill=`` were
    given and where config files are; ``config_dir`` adds a directory to the search path, as
    ``--config-dir`` does."""
    from hydra.core.hydra_config import HydraConfig

    overrides = list(overrides)
    if config_dir is not None:
        # the list replaces train.yaml's: the package's skills stay on it
        overrides.append(f"hydra.searchpath=[file://{config_dir},pkg://torchmanifold.configs]")
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        cfg = compose(name, overrides=overrides, return_hydra_config=True)
    HydraConfig.instance().set_config(cfg)
    with open_dict(cfg):
        # the task overrides as on a command line (hydra.* ones are not the job's)
        del cfg["hydra"]
        if output_dir is not None:
            cfg.paths.output_dir = str(output_dir)
    return cfg


@pytest.fixture(scope="session")
def arm3_checkpoint(tmp_path_factory) -> Path:
    """A small arm3_min_norm model trained by the train pipeline: its checkpoints/model.pt."""
    from torchmanifold.pipeline.train import run

    out = tmp_path_factory.mktemp("arm3_model")
    summary = run(compose_config("train", SMALL_TRAIN + ["logger=none"], output_dir=out))
    return Path(summary["checkpoint"])


def png_drawn(path: Path) -> bool:
    """The file decodes as an image with something drawn on it (not one flat colour)."""
    import matplotlib.image as mpimg

    img = mpimg.imread(path)
    return img.ndim == 3 and min(img.shape[:2]) > 100 and float(img[..., :3].std()) > 0.01
