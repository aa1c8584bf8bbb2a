"""Planning on a learnt manifold: geodesics and paths as trajectories (§IV)."""
from .geodesic import GeodesicResult, GeodesicSettings, geodesic
from .trajectory import Trajectory, path_length, resample_path, time_parameterise

__all__ = ["GeodesicResult", "GeodesicSettings", "geodesic", "Trajectory", "path_length",
           "resample_path", "time_parameterise"]
