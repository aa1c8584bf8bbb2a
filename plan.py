"""Plan geodesic paths on a learnt skill manifold.

    python plan.py                                 # arm3: train a model first, 10 random queries
    python plan.py checkpoint=outputs/train/<date>/<time>/checkpoints/model.pt queries.n=20
                                                   # the checkpoint's own robot and skill
    python plan.py robot=kuka queries.n=8
    python plan.py queries.mode=targets 'queries.start=[0.3,0.2]' 'queries.goal=[0.5,0.6]'
    python plan.py queries.mode=states 'queries.start=[-0.645,1.208,1.848]' \
                   'queries.goal=[0.037,0.846,0.823]'

The config lives in configs/ (plan.yaml: train.yaml's settings and the planner's), typed by
torchmanifold/pipeline/schema.py; the work in torchmanifold.pipeline.plan. A config mistake
prints one line naming it and exits with status 2. Outputs go to Hydra's run dir: paths.npz,
summary.json, paths.png, tensorboard/ (and train/ when a model was trained first).
"""
from pathlib import Path

from omegaconf import DictConfig

from torchmanifold.pipeline.cli import hydra_cli


@hydra_cli(str(Path(__file__).resolve().parent / "configs"), "plan", "plan.py")
def main(cfg: DictConfig) -> float:
    from torchmanifold.pipeline.plan import run

    # the value a Hydra sweeper would minimise (None on a DDP worker of a training run)
    return run(cfg).get("length_mean")


if __name__ == "__main__":
    main()
