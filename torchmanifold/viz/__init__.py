"""See the motion: a browser 3-D viewer of robots, plans, obstacles, data and rollouts
(:class:`Viewer`, on viser; :class:`PlaneViewer` for 2-D skills such as LASA's), and animations of a planned motion as GIF/MP4 files
(:func:`save_animation`, rendered offscreen with matplotlib).

Needs the ``viz`` extra (``pip install -e ".[viz]"``); ``import torchmanifold`` does not import
this package, and importing it imports none of the extra's packages: they are imported when a
viewer or an animation is made, and a missing one raises
:class:`~torchmanifold._extras.MissingExtraError` naming the extra.
"""
from .animation import save_animation
from .geometry import RobotGeometry, robot_geometry
from .motion import Motion, plan_motion, rollout_motion, straight_line
from .plane import PlaneViewer
from .served import free_port
from .viewer import Viewer

__all__ = ["Viewer", "PlaneViewer", "save_animation", "RobotGeometry", "robot_geometry", "Motion", "plan_motion",
           "rollout_motion", "straight_line", "free_port"]
