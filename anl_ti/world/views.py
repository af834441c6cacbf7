"""Seeing a 3D world: one ray caster per texture bank and camera, and the poses it takes.

The environment renders its observations and a known-world map its views with the same
caster (`shared_ray_caster`), so that a view rendered at a pose is the frame the agent would
see there, pixel for pixel.
"""
import functools
import math

import numpy as np

from anl_ti.world.textures import make_texture_bank
from kernels.raycast import CameraConfig, RayCaster

QUARTER_TURN = math.pi / 2  # radians per orientation index


@functools.lru_cache(maxsize=4)
def shared_ray_caster(texture_seed: int, camera: CameraConfig, grey: bool = False) -> RayCaster:
    """One renderer per texture bank, camera and output (RGB or grey) in a process, so its kernel compiles once."""
    return RayCaster(make_texture_bank(texture_seed).images, camera, grey)


def render_poses(positions: np.ndarray, orientations: np.ndarray) -> np.ndarray:
    """(K, 2) row, col and (K,) orientation indices -> (K, 3) row, col, angle for the renderer."""
    return np.column_stack([positions, orientations * QUARTER_TURN])
