"""Train the tangent-space model of a skill manifold.

    python train.py                                          # arm3_min_norm, d=2, K=10
    python train.py robot=kuka model.d=4 model.num_kernels=20
    python train.py robot=arm3 skill=arm3_weighted model.d=auto
    python train.py experiment=kuka trainer=ddp model.solver=autograd
    python train.py skill=lasa skill.shape=Snake                 # demonstrations, no robot
    python train.py --config-dir DIR robot=planar4 skill=reach4  # your own robot (README)

The config lives in configs/ (train.yaml and its groups; DIR/robot/*.yaml and DIR/skill/*.yaml
of --config-dir join them); the work in torchmanifold.pipeline.
Outputs go to Hydra's run dir: checkpoints/model.pt, checkpoints/tangent_field.png, tensorboard/.
"""
import sys

import hydra
from omegaconf import DictConfig


@hydra.main(config_path="configs", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> float:
    from torchmanifold.pipeline import PipelineConfigError, run

    try:
        summary = run(cfg)
    except PipelineConfigError as exc:   # a config mistake: say what, without a traceback
        print(f"train.py: {exc}", file=sys.stderr)
        sys.exit(2)
    return summary["heldout_error"]      # the value a Hydra sweeper would optimise


if __name__ == "__main__":
    main()
