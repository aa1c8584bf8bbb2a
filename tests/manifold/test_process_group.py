"""ReleaseProcessGroup: a gloo group the fit created does not outlive its process."""
from __future__ import annotations

import types

import pytest
import torch
import torch.distributed as dist
from lightning.pytorch.strategies.launchers.multiprocessing import _MultiProcessingLauncher

from torchmanifold.manifold.lightning import trainer as tmt


@pytest.fixture
def gloo_group(tmp_path):
    dist.init_process_group("gloo", init_method=f"file://{tmp_path / 'store'}", rank=0,
                            world_size=1)
    yield
    if dist.is_initialized():
        dist.destroy_process_group()


def trainer_with(launcher):
    return types.SimpleNamespace(strategy=types.SimpleNamespace(launcher=launcher))


def test_a_spawned_worker_releases_its_group_at_teardown(gloo_group):
    launcher = object.__new__(_MultiProcessingLauncher)     # the ddp_spawn worker's launcher
    tmt.ReleaseProcessGroup().teardown(trainer_with(launcher), None, "fit")
    assert not dist.is_initialized()


def test_a_process_that_lives_on_keeps_its_group_until_exit(gloo_group, monkeypatch):
    registered = []
    monkeypatch.setattr(tmt.atexit, "register", registered.append)
    tmt.ReleaseProcessGroup().teardown(trainer_with(None), None, "fit")
    assert dist.is_initialized() and registered == [tmt._destroy_process_group]
    dist.all_reduce(torch.ones(1))          # still usable after the fit


@pytest.mark.parametrize("given", [False, True])
def test_fit_with_trainer_adds_the_callback_once(given):
    from torchmanifold.manifold import fit_manifold

    trainer = tmt.default_trainer(2, callbacks=[tmt.ReleaseProcessGroup()] if given else None)
    x = torch.randn(40, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    x[:, 2] = 0
    fit_manifold(x, d=2, num_kernels=3, solver="autograd", max_iter=2, trainer=trainer)
    assert sum(isinstance(c, tmt.ReleaseProcessGroup) for c in trainer.callbacks) == 1
