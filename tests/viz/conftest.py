import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)

import torchmanifold as tm  # noqa: E402

FIXTURES = Path(__file__).resolve().parent / "fixtures"
MESH_URDF = FIXTURES / "boxes.urdf"


def sweep(robot, b: int = 2, t: int = 9, amplitude: float = 1.0) -> torch.Tensor:
    """(b, t, J) float64 paths inside the joint limits: query i sweeps every joint from 30 % to
    70 % of its range (shifted by i), scaled by ``amplitude``."""
    lo, hi = robot.lower.double(), robot.upper.double()
    s = torch.linspace(0.0, 1.0, t, dtype=torch.float64)[:, None]
    paths = []
    for i in range(b):
        a = lo + (0.3 + 0.05 * i) * (hi - lo)
        e = lo + (0.3 + 0.05 * i + 0.4 * amplitude) * (hi - lo)
        paths.append(a + s * (e - a))
    return torch.stack(paths)


@pytest.fixture(scope="session")
def arm3():
    return tm.load_robot("arm3")


@pytest.fixture(scope="session")
def mesh_robot():
    return tm.Robot.from_urdf(MESH_URDF, "base", "tip")


@pytest.fixture
def viewer_of():
    """viewer_of(robot, **kw): a Viewer, closed after the test."""
    from torchmanifold.viz import Viewer

    made = []

    def make(robot, **kw):
        v = Viewer(robot, **kw)
        made.append(v)
        return v

    yield make
    for v in made:
        v.close()
