"""The CLI's error boundary, unit by unit: which exceptions are the user's and their messages
(the setting in the CLI's spelling, what is wrong, the next step), the checks before working,
the fitted model's fallback save, the Ctrl-C line, and ``debug=true``. The same faults through
the real scripts as subprocesses: tests/pipeline/test_faults.py (integration tier)."""
from __future__ import annotations

import errno
import os
import sys
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from torchmanifold._files import atomic_file
from torchmanifold.pipeline import PipelineConfigError, faults, preflight
from torchmanifold.skills import cache

from .conftest import compose_config
from .test_own_robot import FAST, _user_dir

ROOT = os.geteuid() == 0 if hasattr(os, "geteuid") else False


def _settings(tmp_path):
    return {"data.cache_dir": tmp_path / "data", "hydra.run.dir": tmp_path / "run",
            "paths.checkpoint": tmp_path / "run" / "checkpoints" / "model.pt"}


# ------------------------------------------------------------------ OSErrors on the paths
@pytest.mark.parametrize("code, filename, expected", [
    (errno.EACCES, "data/x.parts/chunk_00000.pt",
     "data.cache_dir={t}/data: permission denied on {t}/data/x.parts/chunk_00000.pt; give a "
     "writable directory with data.cache_dir=DIR"),
    (errno.EROFS, "run/checkpoints/model.pt",
     "paths.checkpoint={t}/run/checkpoints/model.pt: {t}/run/checkpoints/model.pt is on a "
     "read-only file system; give a writable file with paths.checkpoint=FILE"),
    (errno.ENOSPC, "run/train.log",
     "hydra.run.dir={t}/run: no space left on the device writing {t}/run/train.log; free some "
     "space (or lift the limit), or give a writable directory with hydra.run.dir=DIR"),
    (errno.ENOENT, "data", "data.cache_dir={t}/data: {t}/data cannot be created (No such file "
                           "or directory); give a writable directory with data.cache_dir=DIR"),
])
def test_os_errors_name_the_setting(tmp_path, code, filename, expected):
    err = OSError(code, os.strerror(code), str(tmp_path / filename))
    assert faults.os_error_message(err, _settings(tmp_path)) == expected.format(t=tmp_path)


def test_a_file_in_the_way_is_named(tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "checkpoints").write_text("")
    err = NotADirectoryError(errno.ENOTDIR, "Not a directory",
                             str(tmp_path / "run" / "checkpoints" / "model.pt"))
    msg = faults.os_error_message(err, _settings(tmp_path))
    assert msg.startswith(f"paths.checkpoint={tmp_path}/run/checkpoints/model.pt: "
                          f"{tmp_path}/run/checkpoints is a file, not a directory; ")


def test_os_errors_elsewhere_are_bugs_unless_of_the_machine(tmp_path):
    err = PermissionError(errno.EACCES, "Permission denied", "/somewhere/else.txt")
    assert faults.os_error_message(err, _settings(tmp_path)) is None
    assert faults.user_message(err) is None
    full = OSError(errno.ENOSPC, "No space left on device", "/somewhere/else.txt")
    assert faults.os_error_message(full, _settings(tmp_path)) == (
        "no space left on the device writing /somewhere/else.txt; free some space or lift the "
        "limit, then run the same command again")
    # Hydra creating its run directory, before the task: the file is the run dir
    exists = FileExistsError(errno.EEXIST, "File exists", str(tmp_path / "run"))
    (tmp_path / "run").write_text("")
    assert faults.os_error_message(exists, {}, prejob=True) == (
        f"hydra.run.dir={tmp_path}/run: {tmp_path}/run is a file, not a directory; give a "
        f"writable directory with hydra.run.dir=DIR")


def test_a_flush_error_is_traced_to_the_file_being_written(tmp_path):
    resource = pytest.importorskip("resource")
    target = tmp_path / "data" / "x.parts" / "chunk_00001.pt"
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (4096, hard))     # the file-size limit
    try:
        with pytest.raises(OSError) as info:
            with atomic_file(target) as fh:
                fh.write(b"x" * 5000)     # buffered: fails as the file is closed, no filename
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    assert info.value.errno == errno.EFBIG and info.value.filename is None
    msg = faults.user_message(info.value, OmegaConf.create(
        {"data": {"cache_dir": str(tmp_path / "data")}}))
    assert msg == (f"data.cache_dir={tmp_path}/data: {target} exceeds the file-size limit "
                   f"(ulimit -f); free some space (or lift the limit), or give a writable "
                   f"directory with data.cache_dir=DIR")
    assert not target.exists() and list(target.parent.iterdir()) == []


# ------------------------------------------------------------------ damaged files
def test_a_damaged_cache_file_says_data_refresh(tmp_path):
    path = tmp_path / "data" / "reach4_random_seed0.pt"
    path.parent.mkdir()
    path.write_bytes(b"not a torch file at all")
    with pytest.raises(cache.CacheError) as info:
        cache.read(path)
    msg = faults.user_message(info.value, OmegaConf.create(
        {"data": {"cache_dir": str(tmp_path / "data")}}))
    assert msg == (f"data.cache_dir={tmp_path}/data: the cache file {path} is unusable: it is "
                   f"not a torch file (damaged, or another format); rerun with data.refresh=true "
                   f"to regenerate it (or delete {path})")
    torch.save({"x": torch.nn.Linear(1, 1)}, path)              # objects beyond tensors
    with pytest.raises(cache.CacheError) as info:
        cache.read(path)
    msg = faults.user_message(info.value)
    assert "holds objects other than tensors" in msg and "weights_only" not in msg
    assert "data.refresh=true" in msg and "refresh=True" not in msg


def test_a_damaged_chunk_file_says_delete_it(tmp_path):
    path = tmp_path / "reach4_random_seed0.parts" / "chunk_00003.pt"
    path.parent.mkdir()
    path.write_bytes(b"\x00" * 10)
    with pytest.raises(cache.CacheError) as info:
        cache.read(path)
    msg = faults.cache_message(info.value, {"data.cache_dir": tmp_path})
    assert msg.startswith(f"data.cache_dir={tmp_path}: the chunk file {path} is unusable: ")
    assert msg.endswith("; delete it (that chunk is solved again), or rerun with "
                        "data.refresh=true to regenerate the whole dataset")


def test_a_mismatched_cache_file_in_the_clis_spelling(tmp_path):
    err = cache.CacheMismatchError(tmp_path / "a.pt", ["cost", "seed"])
    assert faults.user_message(err) == (
        f"data.cache_dir={tmp_path}: the cache file {tmp_path}/a.pt holds data made with a "
        f"different cost (the cost J(q)); seed (the seed); rerun with data.refresh=true to "
        f"regenerate it in place, or keep both with another data.cache_dir= (or skill.name=)")


@pytest.mark.parametrize("err, expected", [
    (RuntimeError("PytorchStreamReader failed reading zip archive: failed finding central "
                  "directory"), "it is truncated or damaged"),
    (KeyError(101), "it is not a torch file (damaged, or another format)"),
    (Exception("Weights only load failed. ... WeightsUnpickler error: Unsupported global: "
               "GLOBAL fractions.Fraction ... weights_only=False ..."),
     "it holds objects other than tensors and plain containers"),
    (Exception("Weights only load failed. ... WeightsUnpickler error: Unsupported operand 110"),
     "it is not a torch file (damaged, or another format)"),
    (ValueError("something\nelse"), "it cannot be read (ValueError: something)"),
])
def test_unreadable_reasons_are_short(err, expected):
    assert faults.unreadable_reason(err) == expected


def test_yaml_errors_give_file_and_line(tmp_path):
    import yaml

    f = tmp_path / "reach4.yaml"
    f.write_text("name: reach4\ntargets: {type: box, low: [\n")
    with pytest.raises(yaml.YAMLError) as info, open(f) as fh:
        yaml.safe_load(fh)
    assert faults.user_message(info.value) == (
        f"YAML syntax error in {f}, line 3, column 1: expected the node content, but found "
        f"'<stream end>'; fix the file and run again")


def test_bugs_are_not_user_errors():
    assert faults.user_message(RuntimeError("shape mismatch")) is None
    assert faults.user_message(ValueError("an internal check")) is None
    # a user error found in the chain of another exception is still the user's
    try:
        try:
            raise PipelineConfigError("data.n: expected a positive integer, got -3")
        except PipelineConfigError as inner:
            raise RuntimeError("wrapped") from inner
    except RuntimeError as outer:
        assert faults.user_message(outer) == "data.n: expected a positive integer, got -3"


def test_missing_extra_is_a_user_error():
    from torchmanifold._extras import MissingExtraError

    msg = faults.user_message(MissingExtraError("ray", "data.engine=ray"))
    assert msg == ("data.engine=ray needs the 'ray' extra (package 'ray' is not installed): "
                   "pip install 'torchmanifold[ray]'")


def test_debug_switch(monkeypatch):
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    monkeypatch.setattr(sys, "argv", ["train.py", "data.n=3"])
    assert not faults.debug_requested()
    monkeypatch.setattr(sys, "argv", ["train.py", "debug=true"])
    assert faults.debug_requested()
    assert faults.debug_requested(OmegaConf.create({"debug": True}))
    assert not faults.debug_requested(OmegaConf.create({"debug": False}))
    monkeypatch.setenv("HYDRA_FULL_ERROR", "1")
    assert faults.debug_requested(OmegaConf.create({"debug": False}))


# ------------------------------------------------------------------ checks before working
def test_check_dir_accepts_a_new_dir_and_creates_nothing(tmp_path):
    preflight.check_dir("data.cache_dir", tmp_path / "a" / "b", need=1)
    assert list(tmp_path.iterdir()) == []


def test_check_dir_rejects_files(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(PipelineConfigError, match=rf"^data.cache_dir={tmp_path}/f: {tmp_path}/f "
                                                  r"is a file, not a directory; give a writable"):
        preflight.check_dir("data.cache_dir", tmp_path / "f")
    with pytest.raises(PipelineConfigError, match=rf"^hydra.run.dir={tmp_path}/f/run: "
                                                  rf"{tmp_path}/f/run cannot be created: "
                                                  rf"{tmp_path}/f is a file"):
        preflight.check_dir("hydra.run.dir", tmp_path / "f" / "run")
    with pytest.raises(PipelineConfigError, match=rf"^paths.checkpoint={tmp_path}/f/model.pt: "
                                                  rf"its folder {tmp_path}/f is a file"):
        preflight.check_file("paths.checkpoint", tmp_path / "f" / "model.pt")
    with pytest.raises(PipelineConfigError, match=rf"^paths.checkpoint={tmp_path}: {tmp_path} is "
                                                  r"a directory, not a file"):
        preflight.check_file("paths.checkpoint", tmp_path)
    assert [p.name for p in tmp_path.iterdir()] == ["f"]


@pytest.mark.skipif(ROOT, reason="root writes into read-only directories")
def test_check_dir_rejects_a_read_only_dir(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        with pytest.raises(PipelineConfigError, match=rf"^data.cache_dir={ro}: {ro} is not "
                                                      r"writable \(Permission denied\)"):
            preflight.check_dir("data.cache_dir", ro)
        with pytest.raises(PipelineConfigError, match=rf"{ro}/sub cannot be created: {ro} is "
                                                      r"not writable"):
            preflight.check_dir("data.cache_dir", ro / "sub")
    finally:
        ro.chmod(0o755)


def test_check_dir_wants_free_space(tmp_path, monkeypatch):
    usage = type("Usage", (), {"free": 3 * 2 ** 20})
    monkeypatch.setattr(preflight.shutil, "disk_usage", lambda p: usage)
    preflight.check_dir("data.cache_dir", tmp_path, need=2 ** 20)
    with pytest.raises(PipelineConfigError, match=rf"^data.cache_dir={tmp_path}: 3.0 MiB free on "
                                                  r"its file system, the run needs about 16.0 "
                                                  r"MiB; free some space, or give a writable"):
        preflight.check_dir("data.cache_dir", tmp_path, need=16 * 2 ** 20)


# ------------------------------------------------------------------ never lose a model
class _Model:
    """A model whose save fails at the configured path (as a full or read-only folder)."""

    def __init__(self, bad: set):
        self.bad = {Path(p) for p in bad}

    def save(self, path):
        path = Path(path)
        if path in self.bad or any(p in path.parents for p in self.bad):
            raise PermissionError(errno.EACCES, "Permission denied", str(path))
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("model")
        return path


def test_save_model_falls_back_to_the_run_dir(tmp_path):
    ckpt = tmp_path / "run" / "checkpoints" / "model.pt"
    with pytest.raises(PipelineConfigError) as info:
        preflight.save_model(_Model({ckpt}), ckpt, tmp_path / "run")
    assert str(info.value) == (
        f"paths.checkpoint={ckpt}: permission denied on {ckpt}; the fitted model was saved to "
        f"{tmp_path}/run/model.pt instead: move it where you want it, or give a writable file "
        f"with paths.checkpoint=FILE")
    assert (tmp_path / "run" / "model.pt").read_text() == "model"


def test_save_model_falls_back_to_the_temp_dir(tmp_path, monkeypatch):
    monkeypatch.setattr(preflight.tempfile, "tempdir", str(tmp_path / "tmp"))
    ckpt = tmp_path / "run" / "checkpoints" / "model.pt"
    with pytest.raises(PipelineConfigError, match=r"saved to .*/tmp/torchmanifold-\d{8}-\d{6}-"
                                                  r"\d+-model.pt instead") as info:
        preflight.save_model(_Model({tmp_path / "run"}), ckpt, tmp_path / "run")
    saved = Path(str(info.value).split("saved to ")[1].split(" instead")[0])
    assert saved.parent == tmp_path / "tmp" and saved.read_text() == "model"
    with pytest.raises(PipelineConfigError, match=r"no fallback .* could be written either: the "
                                                  r"fitted model is lost"):
        preflight.save_model(_Model({tmp_path}), ckpt, tmp_path / "run")
    assert preflight.save_model(_Model(set()), ckpt, tmp_path / "run") == ckpt


def test_a_failed_checkpoint_save_in_a_cli_run_keeps_the_model(tmp_path, monkeypatch, capsys):
    """train.py end to end (in this process): the checkpoint path passes the checks but its
    save fails after the fit; the model is in the run dir and the message says so."""
    import torchmanifold as tm

    from .test_cli import _main

    user = _user_dir(tmp_path / "cfgs")
    real_save = tm.TangentSpaceModel.save
    ckpt = tmp_path / "run" / "checkpoints" / "model.pt"

    def save(self, path):
        if Path(path) == ckpt:
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return real_save(self, path)

    monkeypatch.setattr(tm.TangentSpaceModel, "save", save)
    err = _main("train", ["--config-dir", str(user), "robot=planar4", "skill=reach4",
                          "data.n=40", f"data.cache_dir={tmp_path / 'data'}",
                          f"hydra.run.dir={tmp_path / 'run'}", *FAST], monkeypatch, capsys)
    assert err.startswith(f"train.py: paths.checkpoint={ckpt}: no space left on the device "
                          f"writing {ckpt}; the fitted model was saved to "
                          f"{tmp_path}/run/model.pt instead")
    model = tm.TangentSpaceModel.load(tmp_path / "run" / "model.pt")
    assert model.anchors.shape == (40, 4) and not ckpt.exists()


# ------------------------------------------------------------------ the settings the user wrote
@pytest.mark.parametrize("overrides, expected", [
    (["data.n=3"], "data.n=3 with model.num_kernels=10: 10 kernels need at least as many "
                   "points, got 3 (skill reach4: D=4); give data.n >= 10 or model.num_kernels "
                   "<= 3"),
    (["model.num_kernels=200"], "model.num_kernels=200 with data.n=100: 200 kernels need at "
                                "least as many points, got 100"),
    (["data.n=12", "model.num_kernels=20"], "data.n=12 with model.num_kernels=20: 20 kernels "
                                            "need at least as many points, got 12"),
])
def test_too_few_points_names_the_setting_given(tmp_path, overrides, expected):
    from torchmanifold.pipeline.train import run

    user = _user_dir(tmp_path / "cfgs")
    cfg = compose_config("train", ["robot=planar4", "skill=reach4", *overrides, *FAST],
                         output_dir=tmp_path / "out", config_dir=user)
    with pytest.raises(PipelineConfigError) as info:
        run(cfg)
    assert str(info.value).startswith(expected)
    assert not (tmp_path / "out").exists()


def test_debug_true_shows_the_traceback(tmp_path, monkeypatch, capsys):
    from .test_cli import _script

    monkeypatch.setattr(sys, "argv", ["train.py", "data.workers=0", "debug=true",
                                      f"hydra.run.dir={tmp_path / 'run'}"])
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    with pytest.raises(SystemExit) as exc:
        _script("train").main()
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert "Traceback" in err and err.strip().splitlines()[-1] == (
        "train.py: data.workers: expected a positive integer, got 0")


# ------------------------------------------------------------------ Ctrl-C
def _parts(cache_dir: Path, stem: str, solved: list[int]) -> None:
    for c, k in enumerate(solved):
        ok = torch.zeros(64, dtype=torch.bool)
        ok[:k] = True
        cache.write(cache_dir / f"{stem}.parts" / f"chunk_{c:05d}.pt",
                    {"key": {}, "chunks": 1, "rows": {"ok": ok}})


def test_interrupt_message_counts_the_kept_chunks(tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["train.py", "robot=planar4", "data.n=300"])
    cfg = OmegaConf.create({"data": {"cache_dir": str(tmp_path), "n": 300, "seed": 0},
                            "skill": {"name": "reach4"}, "robot": {"name": "planar4"}})
    assert faults.interrupt_message("train.py", cfg) == (
        "train.py: interrupted; no data were cached; resume with: python train.py "
        "robot=planar4 data.n=300")
    _parts(tmp_path, "reach4_random_seed0", [60, 60, 60])
    assert faults.kept_data(cfg) == (f"3 of about 5 chunks of oracle work cached in "
                                     f"{tmp_path}/reach4_random_seed0.parts (180 of the 300 "
                                     f"points)")
    # the robot's default skill when no skill= is given
    cfg = OmegaConf.create({"data": {"cache_dir": str(tmp_path), "n": 300, "seed": 0},
                            "skill": None, "robot": {"name": "planar4", "skill": "reach4"}})
    assert faults.kept_data(cfg).startswith("3 of about 5 chunks")


def test_other_entry_points_get_the_same_boundary(tmp_path, capsys):
    """run_guarded (the experiments' __main__): an OSError on a path option names the option,
    Ctrl-C exits 130, a bug keeps its exception."""
    from torchmanifold.pipeline.faults import run_guarded

    blocker = tmp_path / "results"
    blocker.write_text("a file where the results directory belongs")

    ran = []

    def writes():
        ran.append(True)
        (blocker / "table.csv").write_text("x")

    for out in (blocker, blocker / "deeper"):
        with pytest.raises(SystemExit) as stop:
            run_guarded("table9.py", writes, {"--out": str(out)})
        assert stop.value.code == 2
        line = capsys.readouterr().err.strip()
        assert line == (f"table9.py: --out={out}: {blocker} is a file, not a directory; give a "
                        f"writable directory with --out DIR")
    assert not ran                  # refused before the work, not after it

    # an OSError on a path option raised during the work is mapped as well
    def writes_late():
        blocker.unlink()
        blocker.write_text("a file again")
        (blocker / "table.csv").write_text("x")

    blocker.unlink()
    with pytest.raises(SystemExit) as stop:
        run_guarded("table9.py", writes_late, {"--out": str(blocker)})
    assert stop.value.code == 2 and "--out DIR" in capsys.readouterr().err

    def interrupted():
        raise KeyboardInterrupt

    with pytest.raises(SystemExit) as stop:
        run_guarded("table9.py", interrupted)
    assert stop.value.code == 130 and capsys.readouterr().err.strip() == "table9.py: interrupted"

    def bug():
        raise ZeroDivisionError("a bug")

    with pytest.raises(ZeroDivisionError):
        run_guarded("table9.py", bug, {"--out": str(tmp_path)})
