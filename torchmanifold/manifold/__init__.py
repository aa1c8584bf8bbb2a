"""Learning the tangent-space model of a skill manifold (§III)."""
from .dimension import DimensionChoice, heldout_error, select_dimension
from .fit import fit_manifold, prepare_fit
from .graph import GraphNotConnectedError, NeighbourGraph, neighbourhood_graph
from .model import CheckpointError, TangentSpaceModel
from .problem import FitHistory, FitProblem, FitSettings, prepare_graph
from .solvers import SOLVERS, register_solver

__all__ = ["DimensionChoice", "heldout_error", "select_dimension", "FitHistory", "FitProblem", "FitSettings",
           "fit_manifold", "prepare_fit", "prepare_graph", "SOLVERS", "register_solver",
           "GraphNotConnectedError", "NeighbourGraph", "neighbourhood_graph",
           "CheckpointError", "TangentSpaceModel"]
