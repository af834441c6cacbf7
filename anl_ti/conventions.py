"""The conventions every module agrees on (docs/architecture.md, "Conventions")."""
from enum import IntEnum


class Action(IntEnum):
    TURN_LEFT = 0  # o -> o + 1 (mod 4)
    TURN_RIGHT = 1  # o -> o - 1 (mod 4)
    FORWARD = 2


class Orientation(IntEnum):
    EAST = 0  # +col
    NORTH = 1  # -row
    WEST = 2  # -col
    SOUTH = 3  # +row


NUM_ACTIONS = len(Action)
NUM_ORIENTATIONS = len(Orientation)

# (d_row, d_col) of one FORWARD step, indexed by orientation.
ORIENTATION_STEP = ((0, 1), (-1, 0), (0, -1), (1, 0))

FREE = 0
WALL = 1

# A 3D world's lights, as frames are rendered: on (as its map is known) or off.
LIGHTS = ("on", "off")

# The perceptual models of a first-person world (anl_ti/perception/registry.py builds them).
PERCEPTIONS = ("scan", "learned", "hog", "render", "render-lcn")

# A Maze2D depth of 1: the next cell ahead is a wall, so FORWARD leaves the state in place.
BLOCKED_AHEAD_DEPTH = 1

# A belief is "certain" when its max reaches this (docs/architecture.md, "Metrics").
CERTAIN_THRESHOLD = 1.0 - 1e-6
