"""Planning on a learnt manifold: geodesics, projection, manifold distance, trajectories (§IV)."""
from .demonstration import DemonstrationPlanner, Generation, GenerationSettings
from .geodesic import ConstrainedGeodesicResult, GeodesicResult, GeodesicSettings, geodesic
from .projection import (ProjectionResult, ProjectionSettings, centre_distance, manifold_distance,
                         project, projection)
from .trajectory import Trajectory, path_length, resample_path, time_parameterise

__all__ = ["ConstrainedGeodesicResult", "DemonstrationPlanner", "Generation", "GenerationSettings",
           "GeodesicResult", "GeodesicSettings", "geodesic", "ProjectionResult",
           "ProjectionSettings", "centre_distance", "manifold_distance", "project", "projection",
           "Trajectory", "path_length", "resample_path", "time_parameterise"]
