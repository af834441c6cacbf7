"""The held-out maze sets shipped with the package.

Maze2D: each test set was written by `anl mazes maze2d -m M -n 1000 --generator
eller --seed S -o FILE` with the seed below.

Maze3D: the 19 x 19 Kruskal designs of the 3D worlds, three pairwise disjoint sets
(no design equals another one, or its rotation by 90, 180 or 270 degrees, or a
mirror image of either, within a set or across sets): 40 training designs
(textures and landmarks re-drawn every episode), 20 validation designs (model
selection) and 20 test designs (the fixed test worlds of
`anl_ti/world/test_worlds.py`). Each file is `anl mazes maze2d -m 19 -n N
--generator kruskal --seed S -o FILE` (the same original file format; its start
columns hold a seeded start cell of the design, which the 3D worlds do not use).

`tests/test_maze.py` and `tests/test_datasets.py` check that the files still equal
those commands' output.
"""
from pathlib import Path

from anl_ti.errors import AnlError
from anl_ti.maze import MazeSet, load_maze_set

DATA_DIR = Path(__file__).resolve().parent / "data"
TEST_SET_SIZE = 1000
TEST_SET_GENERATOR = "eller"
TEST_SET_SEEDS = {7: 7_000_007, 15: 15_000_015, 21: 21_000_021}

MAZE3D_DESIGN_SIZE = 19
MAZE3D_GENERATOR = "kruskal"
MAZE3D_DESIGN_SETS = ("train", "validation", "test")
MAZE3D_SET_SIZES = {"train": 40, "validation": 20, "test": 20}
MAZE3D_SET_SEEDS = {"train": 19_000_040, "validation": 19_000_020, "test": 19_000_019}


def test_set_path(size: int) -> Path:
    if size not in TEST_SET_SEEDS:
        raise AnlError(f"no shipped test set for m={size} (shipped: {', '.join(map(str, TEST_SET_SEEDS))}); pass --mazes FILE")
    return DATA_DIR / f"maze2d-m{size}-test.npy"


def load_test_set(size: int) -> MazeSet:
    return load_maze_set(test_set_path(size), expected_size=size)


def maze3d_designs_path(name: str) -> Path:
    if name not in MAZE3D_DESIGN_SETS:
        raise AnlError(f"unknown Maze3D design set '{name}' (choose from {', '.join(MAZE3D_DESIGN_SETS)})")
    return DATA_DIR / f"maze3d-{name}.npy"


def load_maze3d_designs(name: str) -> MazeSet:
    """The shipped 19 x 19 designs of one Maze3D set: train, validation or test."""
    return load_maze_set(maze3d_designs_path(name), expected_size=MAZE3D_DESIGN_SIZE)
