"""torchmanifold: learn skill manifolds from example robot motions and plan on them.

Public API::

    import torchmanifold as tm
    robot = tm.load_robot("arm3")
    skill = tm.load_skill("arm3_min_norm")
    data = skill.dataset(n=100, seed=0)
    model = tm.fit_manifold(data, d=2, num_kernels=10)
    res = tm.geodesic(model, start, goal, num_points=20)
"""
from .manifold import (CheckpointError, GraphNotConnectedError, TangentSpaceModel, fit_manifold,
                       neighbourhood_graph, select_dimension)
from .planning import (Box, ConstrainedGeodesicResult, DemonstrationPlanner, GeodesicResult,
                       GeodesicSettings, Obstacles, ObstacleSettings, ProjectionResult,
                       ProjectionSettings, Sphere,
                       Trajectory, centre_distance, geodesic, manifold_distance, path_length, project,
                       projection, resample_path, time_parameterise)
from .planning.ik import ManifoldIKResult, manifold_ik
from .baselines import QuinticController, QuinticSettings, quintic
from .control import (ControllerSettings, ManifoldController, Perturbation, RolloutResult,
                      RolloutSettings, rollout)
from .robots import Robot, available_robots, load_robot
from .skills import (DemonstrationSkill, OracleSettings, Skill, SkillData, available_skills,
                     load_skill, skill_from_config)

__version__ = "0.1.0"

__all__ = ["CheckpointError", "GraphNotConnectedError", "TangentSpaceModel", "fit_manifold",
           "neighbourhood_graph", "select_dimension", "ConstrainedGeodesicResult",
           "GeodesicResult", "GeodesicSettings", "Obstacles", "ObstacleSettings", "Sphere", "Box",
           "DemonstrationPlanner", "DemonstrationSkill",
           "ProjectionResult", "ProjectionSettings", "Trajectory", "centre_distance", "geodesic",
           "ManifoldIKResult", "manifold_distance", "manifold_ik", "path_length", "project",
           "projection", "resample_path", "time_parameterise",
           "QuinticController", "QuinticSettings", "quintic", "ControllerSettings",
           "ManifoldController", "Perturbation", "RolloutResult", "RolloutSettings", "rollout",
           "Robot", "available_robots", "load_robot",
           "OracleSettings", "Skill", "SkillData", "available_skills", "load_skill",
           "skill_from_config"]
