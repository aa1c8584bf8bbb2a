"""Reactive control on learnt skill manifolds and batched rollouts (§IV-C/D, Fig. 6)."""
from .controller import ManifoldController
from .settings import ControllerSettings, check_model_for
from .rollout import Perturbation, RolloutResult, RolloutSettings, random_offsets, rollout

__all__ = ["ControllerSettings", "ManifoldController", "check_model_for", "Perturbation",
           "RolloutResult", "RolloutSettings", "random_offsets", "rollout"]
