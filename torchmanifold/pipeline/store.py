"""Registration of the structured configs in Hydra's ConfigStore (on import, and again by
:func:`register`, idempotent): ``schema/train`` and ``schema/plan`` at the root
(``configs/train.yaml`` and ``configs/plan.yaml`` name them first in their defaults lists), and
``schema/<group>`` for each config group of :data:`GROUPS`."""
from __future__ import annotations

from ..skills.schema import SkillConfig
from .plan_schema import PlanConfig
from .schema import (CallbacksConfig, LoggerConfig, ModelConfig, RobotConfig, TrainConfig,
                     TrainerConfig)

__all__ = ["GROUPS", "register"]

#: the config groups and their schemas (``experiment``: overrides of the whole config)
GROUPS = {"robot": RobotConfig, "skill": SkillConfig, "model": ModelConfig,
          "trainer": TrainerConfig, "logger": LoggerConfig, "callbacks": CallbacksConfig,
          "experiment": TrainConfig}


def register() -> None:
    """Store the schemas in Hydra's ConfigStore (see the module docstring)."""
    from hydra.core.config_store import ConfigStore

    cs = ConfigStore.instance()
    stored = cs.repo.get("schema", {})
    if all(f"{name}.yaml" in stored for name in ("train", "plan", *GROUPS)):
        return                       # stored already (on import): storing again is the same
    cs.store(group="schema", name="train", node=TrainConfig, package="_global_")
    cs.store(group="schema", name="plan", node=PlanConfig, package="_global_")
    for group, node in GROUPS.items():
        cs.store(group="schema", name=group, node=node)


register()
