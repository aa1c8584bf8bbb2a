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


# ---------------------------------------------------------------------------- devices
def _devices():
    out = [pytest.param("cpu", id="cpu")]
    out.append(pytest.param("cuda", id="cuda", marks=pytest.mark.skipif(
        not torch.cuda.is_available(), reason="no CUDA device")))
    return out


@pytest.fixture(params=_devices())
def device(request):
    """Each device a solver runs on: cpu, and cuda (skipped without a GPU)."""
    return torch.device(request.param)


#: the tolerance of a result on another device against the CPU's, per dtype: the kernels sum in
#: other orders, and the solvers' iterations amplify rounding somewhat
DEVICE_ATOL = {torch.float64: 1e-9, torch.float32: 1e-4}


@pytest.fixture
def on_device(device):
    """``on_device(solve, *tensors)``: ``solve`` run on the tensors moved to the test's device,
    its (tensor) result brought back to the CPU; off the CPU it is also checked against the
    CPU's own result to :data:`DEVICE_ATOL` of the result's dtype."""
    def run(solve, *tensors):
        got = solve(*(t.to(device) for t in tensors))
        assert got.device.type == device.type
        got = got.cpu()
        if device.type != "cpu":
            torch.testing.assert_close(got, solve(*tensors), rtol=0,
                                       atol=DEVICE_ATOL[got.dtype])
        return got
    return run


class HostSyncs(torch.overrides.TorchFunctionMode):
    """Counts the operations that read a tensor's values on the host (a synchronisation and a
    device-to-host copy on an accelerator): ``bool``/``int``/``float`` of a tensor, ``item``,
    ``tolist``, ``cpu``, ``numpy``, ``nonzero`` (also behind ``torch.where(mask)``), and
    indexing with a boolean mask. Within :func:`torchmanifold.planning.batch.sync_free` the
    solvers take the accelerator's branches on the CPU, so the count is what a CUDA run would
    do. ``counts`` maps op name to calls; ``total`` sums them.
    """

    READS = {"__bool__", "__int__", "__float__", "__index__", "item", "tolist", "cpu", "numpy",
             "nonzero", "masked_select", "unique", "argwhere", "nonzero_static"}

    def __init__(self):
        super().__init__()
        self.counts: dict[str, int] = {}

    def _hit(self, name):
        self.counts[name] = self.counts.get(name, 0) + 1

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        name = getattr(func, "__name__", str(func))
        if name in self.READS or (name == "where" and len(args) + len(kwargs) == 1):
            self._hit(name)
        elif name in ("__getitem__", "__setitem__") and len(args) > 1:
            index = args[1] if isinstance(args[1], tuple) else (args[1],)
            if any(isinstance(i, torch.Tensor) and i.dtype == torch.bool for i in index):
                self._hit(name + "[mask]")
        return func(*args, **kwargs)

    @property
    def total(self) -> int:
        return sum(self.counts.values())


@pytest.fixture
def host_syncs():
    """A factory of :class:`HostSyncs` counters: ``with host_syncs() as s: ...; s.total``.
    The counter also forces the sync-free policy of the solvers."""
    import contextlib

    from torchmanifold.planning.batch import sync_free

    @contextlib.contextmanager
    def counting():
        counter = HostSyncs()
        with sync_free(), counter:
            yield counter
    return counting
