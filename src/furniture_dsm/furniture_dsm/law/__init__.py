"""The control law, pure (no ROS): what the paper defines, as small compiled kernels.

Public entry points:

- :func:`compute_twists` (controller): commands of n agents from one snapshot (:class:`Bodies`);
- :class:`Params`, :func:`load_params` (params): every parameter, validated;
- the footprint kinds (shapes): :class:`Shape`, :class:`Rectangle`, :class:`Circle`, the registry;
- :data:`LAWS` (laws): the control laws by name, with the stages they run;
- frames (angles, body <-> map twists) and urgency (yield-hdsm's progress watch);
- walls: :class:`Wall`, :func:`pack_walls` (static polylines every agent avoids, issue 26).

Which module holds which equation: ``docs/architecture.md``.
"""

from .bodies import Bodies, Command
from .controller import compute_twists
from .frames import (advance_poses, body_to_map_twist, heading_error, map_to_body_twist, points_to_map, quaternion_yaw,
                     rotate, wrap_angle)
from .kinematics import clip_twist
from .laws import LAW_DESCRIPTIONS, LAWS, RECOMMENDED_LAW, Law, law_of, resolve_law
from .params import Params, check_law, config_dir, load_params, param_specs, params_from_dict, params_to_dict
from .shapes import (SHAPES, Circle, ObstacleField, Rectangle, Shape, footprint_distance, obstacle_field,
                     shape_from_dict, shapes_distance)
from .walls import PackedWalls, Wall, pack_walls

__all__ = ["Bodies", "Command", "compute_twists", "Params", "load_params", "params_from_dict", "params_to_dict",
           "param_specs", "check_law", "config_dir", "LAWS", "LAW_DESCRIPTIONS", "RECOMMENDED_LAW", "Law", "law_of",
           "resolve_law", "Shape", "Rectangle", "Circle", "SHAPES", "shape_from_dict", "ObstacleField",
           "obstacle_field", "footprint_distance", "shapes_distance", "wrap_angle", "heading_error", "quaternion_yaw",
           "rotate", "points_to_map", "body_to_map_twist", "map_to_body_twist", "advance_poses", "clip_twist", "Wall",
           "PackedWalls", "pack_walls"]
