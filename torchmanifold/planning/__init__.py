"""Planning on a learnt manifold: geodesics, projection, manifold distance, trajectories (§IV)."""
from .demonstration import DemonstrationPlanner, Generation, GenerationSettings
from .geodesic import GeodesicResult, GeodesicSettings
from .obstacles import Box, ConstrainedGeodesicResult, Obstacles, ObstacleSettings, Sphere
from .projection import ProjectionResult, centre_distance, manifold_distance, project, projection
from .projection_path import ProjectionSettings
from .trajectory import Trajectory, path_length, resample_path, time_parameterise
from .api import geodesic  # noqa: E402  (last: the name geodesic is the function, not the module)

__all__ = ["ConstrainedGeodesicResult", "DemonstrationPlanner", "Generation", "GenerationSettings",
           "GeodesicResult", "GeodesicSettings", "geodesic", "Obstacles", "ObstacleSettings",
           "Sphere", "Box",
           "ProjectionResult", "ProjectionSettings", "centre_distance", "manifold_distance",
           "project", "projection",
           "Trajectory", "path_length", "resample_path", "time_parameterise"]
