"""Train the tangent-space model of a skill manifold.

    python train.py                                          # arm3_min_norm, d=2, K=10
    python train.py robot=kuka model.d=4 model.num_kernels=20
    python train.py robot=arm3 skill=arm3_weighted model.d=auto
    python train.py experiment=kuka trainer=ddp model.solver=autograd
    python train.py skill=lasa skill.shape=Snake                 # demonstrations, no robot
    python train.py --config-dir DIR robot=planar4 skill=reach4  # your own robot (README)

The config lives in configs/ (train.yaml and its groups; the shipped skills are package data,
torchmanifold/configs/skill/; DIR/robot/*.yaml and DIR/skill/*.yaml of --config-dir join them),
typed by torchmanifold/pipeline/schema.py; the work in torchmanifold.pipeline. A config mistake
(an unknown key, a wrong type, a YAML error, an impossible robot/skill pair) prints one line
naming it and exits with status 2.
Outputs go to Hydra's run dir: checkpoints/model.pt, checkpoints/tangent_field.png, tensorboard/.
"""
from pathlib import Path

from omegaconf import DictConfig

from torchmanifold.pipeline.cli import hydra_cli


@hydra_cli(str(Path(__file__).resolve().parent / "configs"), "train", "train.py")
def main(cfg: DictConfig) -> float:
    from torchmanifold.pipeline import run

    return run(cfg)["heldout_error"]     # the value a Hydra sweeper would optimise


if __name__ == "__main__":
    main()
