"""Named constants of the simulated quadrotor and scene, in one place (SI units)."""

from __future__ import annotations

import math

GRAVITY = 9.81
"""m/s²."""

# Airframe: a ≈1.8 kg quadrotor on a 450 mm frame (motor-to-motor diagonal), X layout.
MASS = 1.8
"""kg."""
ARM_LENGTH = 0.225
"""Centre to motor, m (half the 450 mm diagonal)."""
INERTIA = (0.025, 0.025, 0.045)
"""Principal moments about body x, y, z (FLU), kg·m²."""
ROTOR_MAX_THRUST = 9.0
"""Per rotor, N (thrust-to-weight ≈ 2)."""
ROTOR_TIME_CONSTANT = 0.02
"""First-order lag of rotor thrust, s."""
YAW_MOMENT_COEFF = 0.016
"""Reaction torque per newton of thrust, N·m/N."""
ROTOR_ANGLES = (math.pi / 4, 3 * math.pi / 4, 5 * math.pi / 4, 7 * math.pi / 4)
"""Rotor azimuths in the body frame, rad: front-left, rear-left, rear-right, front-right."""
ROTOR_SPIN = (-1.0, 1.0, -1.0, 1.0)
"""Sign of each rotor's reaction torque about body z (+1: counter-clockwise seen from above)."""
COLLISION_RADIUS = 0.3
"""Radius of the drone's collision cylinder (frame and propellers), m."""
COLLISION_HALF_HEIGHT = 0.06
"""Half height of the collision cylinder, m."""

# Camera: front RGB, 70° horizontal field of view (REFERENCE.md).
CAMERA_HFOV_DEG = 70.0
CAMERA_OFFSET = (0.12, 0.0, 0.03)
"""Camera position in the body frame (FLU), m."""

# Names in the MuJoCo model.
DRONE_BODY = "drone"
DRONE_GEOM = "drone_hull"
CAMERA_NAME = "front"
ROTOR_SITES = ("rotor0", "rotor1", "rotor2", "rotor3")
GROUND_GEOM = "ground"
TREE_GEOM_PREFIX = "tree"

# Start and end of a flight along the row, m (world x).
START_X = -2.0
"""The drone starts this far before the first tree, m."""
END_MARGIN = 1.0
"""A flight is complete this far past the last tree, m."""
