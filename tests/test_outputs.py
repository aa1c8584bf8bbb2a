"""Run outputs: files follow the user's umask, and Lightning's chatter stays off the console."""
import logging
import os
import stat

import pytest

from torchmanifold._files import atomic_file
from torchmanifold.pipeline.logging import (LIGHTNING_CHATTER_LOGGERS, LightningChatterFilter,
                                            quiet_lightning)


@pytest.fixture
def umask():
    """Set the process umask for one test; restore it afterwards."""
    old = os.umask(0o022)
    os.umask(old)
    yield lambda mask: os.umask(mask)
    os.umask(old)


@pytest.mark.parametrize("mask, expected", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664),
                                            (0o027, 0o640)])
def test_atomic_file_follows_umask(tmp_path, umask, mask, expected):
    umask(mask)
    target = tmp_path / "sub" / "out.bin"
    with atomic_file(target) as fh:
        fh.write(b"abc")
    assert target.read_bytes() == b"abc"
    assert stat.S_IMODE(target.stat().st_mode) == expected
    # what an ordinary open() gives under the same umask
    plain = tmp_path / "plain.bin"
    plain.write_bytes(b"")
    assert stat.S_IMODE(plain.stat().st_mode) == expected


def test_atomic_file_failure_leaves_nothing(tmp_path, umask):
    umask(0o022)
    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_file(target, "w") as fh:
            fh.write("half")
            raise RuntimeError("boom")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]


@pytest.mark.parametrize("message", [
    "GPU available: False, used: False",
    "TPU available: False, using: 0 TPU cores",
    "HPU available: False, using: 0 HPUs",
    "💡 Tip: For seamless cloud logging and experiment tracking, try installing [litlogger]",
    "💡 Tip: For seamless cloud uploads and versioning, try installing [litmodels]",
    "`Trainer.fit` stopped: `max_epochs=30` reached.",
    "LOCAL_RANK: 0 - CUDA_VISIBLE_DEVICES: [0]",
    "Initializing distributed: GLOBAL_RANK: 0, MEMBER: 1/2",
    "----------------------------------------------------------------------------------------------------\n"
    "distributed_backend=gloo\nAll distributed processes registered. Starting with 2 processes\n",
])
def test_filter_drops_lightning_chatter(message):
    record = logging.LogRecord("lightning.pytorch.utilities.rank_zero", logging.INFO, __file__, 1,
                               message, None, None)
    assert LightningChatterFilter().filter(record) is False


@pytest.mark.parametrize("message", ["fitting: als solver, d=2, K=10", "GPU available but not used.",
                                     "my callback: epoch 3", "Tip: a user's own line"])
def test_filter_keeps_other_lines(message):
    record = logging.LogRecord("lightning.pytorch.utilities.rank_zero", logging.INFO, __file__, 1,
                               message, None, None)
    assert LightningChatterFilter().filter(record) is True


class _Collect(logging.Handler):
    def __init__(self):
        super().__init__()
        self.lines = []

    def emit(self, record):
        self.lines.append(record.getMessage())


def test_trainer_banners_are_silenced(tmp_path):
    """A real Trainer on CPU: its banners never reach a handler; a user's rank_zero_info does."""
    import lightning as L
    from lightning.pytorch.utilities import rank_zero_info

    quiet_lightning()
    quiet_lightning()                                     # idempotent: one filter per logger
    for name in LIGHTNING_CHATTER_LOGGERS:
        assert sum(isinstance(f, LightningChatterFilter)
                   for f in logging.getLogger(name).filters) == 1
    collect = _Collect()
    logger = logging.getLogger("lightning.pytorch.utilities.rank_zero")
    logger.addHandler(collect)
    level = logger.level
    logger.setLevel(logging.INFO)
    try:
        L.Trainer(accelerator="cpu", devices=1, default_root_dir=str(tmp_path),
                  enable_progress_bar=False, enable_model_summary=False)
        rank_zero_info("library line")
    finally:
        logger.removeHandler(collect)
        logger.setLevel(level)
    assert collect.lines == ["library line"]
