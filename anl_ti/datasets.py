"""The held-out Maze2D test sets shipped with the package.

Each was written by `anl mazes maze2d -m M -n 1000 --generator eller --seed S -o FILE`
with the seed below; `tests/test_datasets.py` checks that the files still equal
that command's output.
"""
from pathlib import Path

from anl_ti.errors import AnlError
from anl_ti.maze import MazeSet, load_maze_set

DATA_DIR = Path(__file__).resolve().parent / "data"
TEST_SET_SIZE = 1000
TEST_SET_GENERATOR = "eller"
TEST_SET_SEEDS = {7: 7_000_007, 15: 15_000_015, 21: 21_000_021}


def test_set_path(size: int) -> Path:
    if size not in TEST_SET_SEEDS:
        raise AnlError(f"no shipped test set for m={size} (shipped: {', '.join(map(str, TEST_SET_SEEDS))}); pass --mazes FILE")
    return DATA_DIR / f"maze2d-m{size}-test.npy"


def load_test_set(size: int) -> MazeSet:
    return load_maze_set(test_set_path(size), expected_size=size)
