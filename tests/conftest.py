import os
import tempfile

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

# Tests never write into the repository (or into a user's own cache): the dataset cache of the
# whole session is a fresh temporary folder. Datasets the repository ships (data/shipped/) are
# read from there; anything else the oracle makes lands in this folder and is gone afterwards.
_DATA = tempfile.TemporaryDirectory(prefix="torchmanifold-test-data-")
os.environ["TORCHMANIFOLD_DATA"] = _DATA.name

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def arm3_data():
    """arm3_min_norm: the 651-point grid solved by the oracle and the 100-point training subset."""
    import torchmanifold as tm

    skill = tm.load_skill("arm3_min_norm")
    return skill, skill.pool_dataset(progress=False), skill.dataset(100, seed=0, progress=False)
