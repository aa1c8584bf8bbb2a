"""Learning the tangent-space model of a skill manifold (§III)."""
from .dimension import DimensionChoice, select_dimension
from .fit import FitHistory, FitSettings, fit_manifold, prepare_graph
from .graph import GraphNotConnectedError, NeighbourGraph, neighbourhood_graph
from .model import CheckpointError, TangentSpaceModel

__all__ = ["DimensionChoice", "select_dimension", "FitHistory", "FitSettings", "fit_manifold",
           "prepare_graph", "GraphNotConnectedError", "NeighbourGraph", "neighbourhood_graph",
           "CheckpointError", "TangentSpaceModel"]
