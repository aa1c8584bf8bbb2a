"""Package data: the shipped skill configs, ``skill/<name>.yaml`` (schema:
:class:`torchmanifold.skills.schema.SkillConfig`).

They are read by :func:`tm.load_skill` and, through Hydra's search path entry
``pkg://torchmanifold.configs`` (``configs/train.yaml``, ``configs/plan.yaml``), by
``python train.py skill=<name>``: one file per skill, inside the installed package.
"""
