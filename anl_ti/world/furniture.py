"""Random furniture for the depth network's training mazes: blocks lower than the walls on free cells.

A maze has only full-height walls, so a depth network trained on mazes alone reads a desk as
floor and reports the wall behind it; the map design counts the desk as occupied (as the
office's does: anl_ti/world/office.py). `furnish` puts a few rectangular blocks of random size,
height and texture (drawn from the world's own texture split) on a world's free cells, as the
office's furniture is drawn (`World.block_height`): an obstacle like a wall, rendered lower,
with a top face. Nothing of the office goes in: no plan, no piece, no texture choice of it.
"""
from dataclasses import dataclass, replace

import numpy as np

from anl_ti.conventions import FREE, WALL
from anl_ti.world.maze_world import World
from anl_ti.world.textures import TextureBank

# The pools a block's texture is drawn from (a wall's or a floor's look).
BLOCK_SURFACES = ("wall", "floor")


@dataclass(frozen=True)
class FurnitureConfig:
    """How many blocks a world gets, how big and how high (in grid cells; the eye is 3 cells up, the
    walls 6)."""

    max_blocks: int = 16
    min_side: int = 1
    max_side: int = 6
    min_height: float = 1.5
    max_height: float = 5.5


def furnish(world: World, bank: TextureBank, split: str, rng: np.random.Generator,
            config: FurnitureConfig = FurnitureConfig()) -> World:
    """`world` with 1 to `config.max_blocks` blocks on its free cells (module docstring); its free cells
    stay free elsewhere, and its walls and landmarks as they were."""
    occupancy = world.occupancy.copy()
    block_height = (np.zeros(occupancy.shape, dtype=np.float32) if world.block_height is None
                    else world.block_height.copy())
    face_texture, floor_texture = world.face_texture.copy(), world.floor_texture.copy()
    free = world.free_cells()
    for _ in range(rng.integers(1, config.max_blocks + 1)):
        row, col = free[rng.integers(len(free))]
        rows, cols = rng.integers(config.min_side, config.max_side + 1, size=2)
        area = np.zeros(occupancy.shape, dtype=bool)
        area[row:row + rows, col:col + cols] = True
        area &= occupancy == FREE
        texture = int(rng.choice(bank.pool(BLOCK_SURFACES[rng.integers(len(BLOCK_SURFACES))], split)))
        occupancy[area] = WALL
        block_height[area] = rng.uniform(config.min_height, config.max_height)
        face_texture[area] = texture
        floor_texture[area] = texture  # the block's top face
    return replace(world, occupancy=occupancy, block_height=block_height, face_texture=face_texture,
                   floor_texture=floor_texture)
