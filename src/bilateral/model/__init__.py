"""The Python side of the physics: delay profiles, forces, the expression parser, shaping,
sub-task costs, actuators, controllers and robots (planar chains, URDF trees, proven model bounds)."""
