"""train.py / plan.py on a config mistake: one line on stderr naming the key (or file), exit
status 2, before any work — for Hydra's composition errors (a wrong type, an unknown key, an
unknown group option, a YAML syntax error in a user's config) and the pipeline's own
(a value out of range, a skill of another robot). The structured configs are complete: every
group is registered, and TrainerConfig names only Trainer parameters."""
from __future__ import annotations

import importlib.util
import inspect
import os
import subprocess
import sys

import pytest
from hydra import compose, initialize_config_dir

from torchmanifold.pipeline import plan_schema, schema

from .conftest import CONFIGS, REPO
from .test_own_robot import SKILL_YAML, _user_dir


def _script(name: str):
    spec = importlib.util.spec_from_file_location(f"{name}_script", REPO / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _no_work(run_dir) -> bool:
    """Nothing but Hydra's own files (.hydra/, the job log) in the run dir: no data, no model."""
    return not run_dir.exists() or all(p.name == ".hydra" or p.suffix == ".log"
                                       for p in run_dir.iterdir())


def _main(name: str, args, monkeypatch, capsys) -> str:
    """Run ``<name>.py args`` in this process (argv patched); return its stderr, asserting exit
    status 2."""
    monkeypatch.setattr(sys, "argv", [str(REPO / f"{name}.py"), *args])
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    with pytest.raises(SystemExit) as exc:
        _script(name).main()
    err = capsys.readouterr().err
    assert exc.value.code == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    return err


@pytest.mark.parametrize("name, args, pattern", [
    ("train", ["model.num_kernels=many"], "model.num_kernels"),        # a wrong type
    ("train", ["model.kernels=20"], "model.kernels"),                  # an unknown key
    ("train", ["+model.kernels=20"], "model.kernels: unknown key"),    # appended past the schema
    ("train", ["data.workers=0"], "data.workers: expected a positive integer"),
    ("train", ["robot=kuka", "skill=arm3_weighted"], "skill=arm3_weighted is a skill of robot"),
    ("train", ["skill=nonexistent"], "skill"),                         # an unknown option
    ("plan", ["queries.n=ten"], "queries.n"),
    ("plan", ["queries.mode=bogus"], "queries.mode: expected one of"),
    ("plan", ["geodesic.steps=3"], "geodesic.steps"),
])
def test_config_mistakes_exit_2_naming_the_key(tmp_path, monkeypatch, capsys, name, args, pattern):
    err = _main(name, [*args, f"hydra.run.dir={tmp_path / 'run'}"], monkeypatch, capsys)
    assert err.startswith(f"{name}.py: ") and pattern in err
    assert _no_work(tmp_path / "run")


def test_user_yaml_errors_name_the_file_or_key(tmp_path, monkeypatch, capsys):
    user = _user_dir(tmp_path / "cfgs")
    common = ["--config-dir", str(user), "robot=planar4", "skill=reach4",
              f"hydra.run.dir={tmp_path / 'run'}"]
    (user / "skill" / "reach4.yaml").write_text(SKILL_YAML + "colour: red\n")
    err = _main("train", common, monkeypatch, capsys)
    assert "skill.colour" in err or "colour" in err
    (user / "skill" / "reach4.yaml").write_text(SKILL_YAML.replace("weights: [1, 1, 1, 1]",
                                                                   "weights: [a, b]"))
    assert "weights" in _main("train", common, monkeypatch, capsys)
    (user / "skill" / "reach4.yaml").write_text(SKILL_YAML + "targets: {type: box, low: [\n")
    err = _main("train", common, monkeypatch, capsys)
    assert "reach4.yaml" in err or "skill/reach4" in err
    (user / "skill" / "reach4.yaml").write_text(SKILL_YAML)
    (user / "robot" / "planar4.yaml").write_text(f"name: planar4\nurdf: {user}/planar4.urdf\n"
                                                 f"root: base\ntip: tip\nlinks: 3\n")
    assert "robot.links" in _main("train", common, monkeypatch, capsys)
    assert _no_work(tmp_path / "run")


@pytest.mark.integration
def test_scripts_exit_2_as_subprocesses(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
           "MPLBACKEND": "Agg"}
    env.pop("HYDRA_FULL_ERROR", None)
    for script, arg, key in (("train.py", "model.d=[1]", "model.d"),
                             ("plan.py", "queries.bogus=1", "queries.bogus")):
        proc = subprocess.run([sys.executable, str(REPO / script), arg,
                               f"hydra.run.dir={tmp_path / 'run'}"], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=300)
        assert proc.returncode == 2, proc.stderr[-3000:]
        assert proc.stderr.startswith(f"{script}: ") and key in proc.stderr
        assert "Traceback" not in proc.stderr
    assert _no_work(tmp_path / "run")


def test_every_group_has_a_registered_schema():
    from hydra.core.config_store import ConfigStore

    stored = ConfigStore.instance().list("schema")
    for group in ("robot", "skill", "model", "trainer", "logger", "callbacks", "experiment",
                  "train", "plan"):
        assert f"{group}.yaml" in stored
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        cfg = compose("train")
    assert type(cfg.model._metadata.object_type).__name__ == "type"
    assert cfg.model._metadata.object_type is schema.ModelConfig
    assert cfg.robot._metadata.object_type is schema.RobotConfig
    assert cfg.trainer._metadata.object_type is schema.TrainerConfig


def test_trainer_schema_names_trainer_parameters():
    from lightning.pytorch import Trainer

    params = set(inspect.signature(Trainer.__init__).parameters)
    fields = {f for f in schema.TrainerConfig.__dataclass_fields__ if f != "_target_"}
    assert fields <= params, fields - params


def test_derived_overrides_follow_the_settings():
    from torchmanifold.planning import GeodesicSettings
    from torchmanifold.skills.oracle_settings import OracleSettings
    from torchmanifold.skills.schema import OracleConfig

    for block, settings, exclude in (
            (plan_schema.GeodesicOverrides, GeodesicSettings, {"num_points"}),
            (OracleConfig, OracleSettings, set())):
        assert set(block.__dataclass_fields__) == set(settings.__dataclass_fields__) - exclude
        assert all(v is None for v in vars(block()).values())
