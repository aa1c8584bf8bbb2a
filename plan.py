"""Plan geodesic paths on a learnt skill manifold.

    python plan.py                                 # arm3: train a model first, 10 random queries
    python plan.py checkpoint=outputs/train/<date>/<time>/checkpoints/model.pt queries.n=20
                                                   # the checkpoint's own robot and skill
    python plan.py robot=kuka queries.n=8
    python plan.py queries.mode=targets 'queries.start=[0.3,0.2]' 'queries.goal=[0.5,0.6]'
    python plan.py queries.mode=states 'queries.start=[-0.645,1.208,1.848]' \
                   'queries.goal=[0.037,0.846,0.823]'

The config lives in configs/ (plan.yaml extends train.yaml); the work in
torchmanifold.pipeline.plan. Outputs go to Hydra's run dir: paths.npz, summary.json, paths.png,
tensorboard/ (and train/ when a model was trained first).
"""
import sys

import hydra
from omegaconf import DictConfig


@hydra.main(config_path="configs", config_name="plan", version_base="1.3")
def main(cfg: DictConfig) -> float:
    from torchmanifold.pipeline import PipelineConfigError
    from torchmanifold.pipeline.plan import run

    try:
        summary = run(cfg)
    except PipelineConfigError as exc:   # a config mistake: say what, without a traceback
        print(f"plan.py: {exc}", file=sys.stderr)
        sys.exit(2)
    return summary.get("length_mean")    # the value a Hydra sweeper would minimise (None on a
                                         # DDP worker of a training run)


if __name__ == "__main__":
    main()
