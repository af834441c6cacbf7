"""Episodes on fixed 3D worlds, and where in a world the agent's disc fits.

What the environment, the fixed test worlds and the trainers' draws share, below all of them:
an `EpisodeSet` (fixed worlds, starts, episode ids, noise seed), the test for a disc of the
agent's radius against a world's walls (`disc_hits_wall`, which the motion model sweeps with),
and a uniformly random feasible start (`random_start`).
"""
from dataclasses import dataclass, replace

import numpy as np

from anl_ti.conventions import NUM_ORIENTATIONS
from anl_ti.world.maze_world import World

AGENT_RADIUS = 0.25  # cells (10 cm): the agent is a disc


@dataclass(frozen=True)
class EpisodeSet:
    """Episodes on fixed worlds as the evaluator takes them (`len`, slices, `size`): episode k
    runs in `worlds[world_index[k]]` from `starts[k]`, and its motion noise comes from the
    generator of (seed, episode_ids[k]), so no figure depends on how episodes are batched.
    Environments whose episodes share a world share the World object (see
    anl_ti.perception.base.unique_worlds)."""

    worlds: tuple  # (N,) World
    episode_ids: np.ndarray  # (E,) int64
    world_index: np.ndarray  # (E,) int64
    starts: np.ndarray  # (E, 3) float64 row, col, orientation
    seed: int = 0

    def __len__(self) -> int:
        return len(self.episode_ids)

    def __getitem__(self, part: slice) -> "EpisodeSet":
        return replace(self, episode_ids=self.episode_ids[part], world_index=self.world_index[part],
                       starts=self.starts[part])

    @property
    def size(self) -> int:
        """The side of the worlds' grid."""
        return self.worlds[0].occupancy.shape[0]

    def episode_worlds(self) -> list:
        return [self.worlds[index] for index in self.world_index]


def disc_hits_wall(occupancy: np.ndarray, env: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """(K,) bool: the disc at centre (K, 2) row, col overlaps a wall cell (or leaves the grid) of its env."""
    rows, cols = occupancy.shape[1:]
    base = np.floor(centre).astype(np.int64)  # (K, 2)
    hits = np.zeros(len(centre), dtype=bool)
    for d_row in (-1, 0, 1):  # radius < 0.5: only the 3x3 neighbourhood can touch
        for d_col in (-1, 0, 1):
            cell_row, cell_col = base[:, 0] + d_row, base[:, 1] + d_col
            inside = (cell_row >= 0) & (cell_row < rows) & (cell_col >= 0) & (cell_col < cols)
            wall = ~inside
            wall[inside] = occupancy[env[inside], cell_row[inside], cell_col[inside]] != 0
            # Distance from the centre to the nearest point of that cell.
            gap_row = np.maximum(np.maximum(cell_row - centre[:, 0], centre[:, 0] - (cell_row + 1)), 0)
            gap_col = np.maximum(np.maximum(cell_col - centre[:, 1], centre[:, 1] - (cell_col + 1)), 0)
            hits |= wall & (gap_row**2 + gap_col**2 < radius**2)
    return hits


def random_start(world: World, radius: float, rng: np.random.Generator) -> tuple[np.ndarray, int]:
    """A uniformly random position where a disc of `radius` is free, and an orientation."""
    free = world.free_cells()
    occupancy = world.occupancy[None]
    while True:
        position = free[rng.integers(len(free))] + rng.random(2)
        if not disc_hits_wall(occupancy, np.zeros(1, dtype=np.int64), position[None], radius)[0]:
            return position, int(rng.integers(NUM_ORIENTATIONS))
