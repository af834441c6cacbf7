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

Maze2D's training and validation mazes never touch the shipped test sets (`HeldOut`,
`TrainingMazes`, `validation_set`): no (design, start pose) pair of a test set is used for
training, and for m >= 15 no design of a test set is (7x7 has only a few hundred designs, so
there designs repeat and only the pairs are held out).
"""
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from anl_ti.conventions import FREE, NUM_ORIENTATIONS
from anl_ti.errors import AnlError
from anl_ti.maze import GENERATORS, MazeSet, generate_maze_set, load_maze_set, random_design, random_start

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

# Training and validation mazes. From this size on, whole designs of the held-out sets are excluded.
DESIGN_EXCLUSION_SIZE = 15
VALIDATION_SEED_OFFSET = 1  # the validation set's seed: the test set's plus this
VALIDATION_GENERATOR = "eller"
# Designs drawn per pool slot before the pool is declared impossible (every design held out).
POOL_DRAWS_PER_DESIGN = 100


@dataclass(frozen=True)
class HeldOut:
    """Designs and (design, start) pairs that training must not draw."""

    designs: frozenset
    pairs: frozenset

    @staticmethod
    def of(sets: list[MazeSet]) -> "HeldOut":
        designs, pairs = set(), set()
        for maze_set in sets:
            for design, start in zip(maze_set.designs, maze_set.starts):
                designs.add(design.tobytes())
                pairs.add((design.tobytes(), tuple(int(v) for v in start)))
        return HeldOut(frozenset(designs), frozenset(pairs))

    def excludes_design(self, design: np.ndarray) -> bool:
        return design.shape[0] >= DESIGN_EXCLUSION_SIZE and design.tobytes() in self.designs

    def excludes_pair(self, design: np.ndarray, start: np.ndarray) -> bool:
        return (design.tobytes(), tuple(int(v) for v in start)) in self.pairs


def validation_set(size: int, count: int) -> MazeSet:
    """Held-out Eller mazes for model selection, disjoint from the test set like training is."""
    seed = TEST_SET_SEEDS.get(size, size) + VALIDATION_SEED_OFFSET
    held_out = HeldOut.of([load_test_set(size)]) if size in TEST_SET_SEEDS else HeldOut(frozenset(), frozenset())
    candidates = generate_maze_set(size, count * 2, VALIDATION_GENERATOR, seed)
    keep = [
        k for k in range(len(candidates))
        if not held_out.excludes_design(candidates.designs[k]) and not held_out.excludes_pair(candidates.designs[k], candidates.starts[k])
    ][:count]
    return MazeSet(candidates.designs[keep], candidates.starts[keep])


def held_out_sets(size: int, validation_count: int) -> HeldOut:
    sets = [validation_set(size, validation_count)]
    if size in TEST_SET_SEEDS:
        sets.append(load_test_set(size))
    return HeldOut.of(sets)


class TrainingMazes:
    """A pool of designs from both generators; start poses drawn per episode."""

    def __init__(self, size: int, pool_size: int, held_out: HeldOut, rng: np.random.Generator):
        self.held_out = held_out
        self.rng = rng
        held_starts = Counter(design for design, _ in held_out.pairs)  # design bytes -> its held-out starts
        designs = []
        for _ in range(POOL_DRAWS_PER_DESIGN * pool_size):
            if len(designs) == pool_size:
                break
            design = random_design(size, GENERATORS[len(designs) % len(GENERATORS)], rng)
            # A design whose every start pose is held out could never be drawn with a start.
            every_start_held = held_starts[design.tobytes()] >= NUM_ORIENTATIONS * int(np.sum(design == FREE))
            if not held_out.excludes_design(design) and not every_start_held:
                designs.append(design)
        if len(designs) < pool_size:
            raise AnlError(f"the held-out mazes leave no training design of size {size}")
        self.designs = np.stack(designs)  # (P, m, m)

    def draw(self, count: int) -> MazeSet:
        picked = self.designs[self.rng.integers(len(self.designs), size=count)]
        starts = []
        for design in picked:
            start = random_start(design, self.rng)
            while self.held_out.excludes_pair(design, start):
                start = random_start(design, self.rng)
            starts.append(start)
        return MazeSet(picked, np.stack(starts))
