"""The fixed Maze3D test worlds and their seeded test episodes.

A test world is a design plus its textures and landmark placement, rebuilt
deterministically: design i of a set (the 20 shipped test designs of
`anl_ti/datasets.py` by default, or any (N, 19, 19) designs, e.g. from a maze
file) is built by `build_world` with a generator seeded by (TEST_WORLD_SEED,
K, i). The seed does not include the split: the seen and the unseen world of
one design and K have the same landmark placement and take their textures at
the same pool positions, i.e. from the same families (see `build_world`), so the
two columns differ only in how familiar the textures are.

Test episodes: with N worlds, episode e runs in world e % N (so any first n
episodes spread over all worlds) and starts at a pose drawn from the episode's
own generator, child e of SeedSequence((TEST_START_SEED, seed)): uniform over
the positions where the agent's disc fits, orientation uniform. 1000 episodes
on the 20 shipped worlds are 50 starts in each. A start depends only on (seed,
e) and the world's design, not on batching, the split or K.
"""
from dataclasses import dataclass

import numpy as np

from anl_ti.datasets import load_maze3d_designs
from anl_ti.errors import AnlError
from anl_ti.maze import POSE_COLUMNS
from anl_ti.world.episodes import AGENT_RADIUS, EpisodeSet, random_start
from anl_ti.world.maze_world import LANDMARK_COUNTS, World, WorldConfig, build_world
from anl_ti.world.textures import SPLITS, TEXTURE_SEED, make_texture_bank

TEST_WORLD_SEED = 13_000_013
TEST_START_SEED = 13_000_050
EPISODES_PER_WORLD = 50
TEST_EPISODES = 1000  # 50 starts in each of the 20 shipped test worlds


@dataclass(frozen=True)
class EpisodeStarts:
    """Which world every test episode runs in and where it starts."""

    episode_ids: np.ndarray  # (E,) int64
    world_index: np.ndarray  # (E,) int64 index into the worlds
    starts: np.ndarray  # (E, 3) float64 row, col (cells), orientation

    def __len__(self) -> int:
        return len(self.episode_ids)


def test_worlds(
    split: str,
    landmarks: int,
    designs: np.ndarray | None = None,
    world_config: WorldConfig = WorldConfig(),
    texture_seed: int = TEXTURE_SEED,
) -> list[World]:
    """The fixed worlds of (split, K) on the given (N, m, m) designs (default: the shipped test
    designs), drawn on `world_config`'s grid and textured from the bank of `texture_seed`."""
    if split not in SPLITS:
        raise AnlError(f"unknown texture split '{split}' (choose from {', '.join(SPLITS)})")
    if landmarks not in LANDMARK_COUNTS:
        raise AnlError(f"landmarks must be one of {LANDMARK_COUNTS}, got {landmarks}")
    designs = load_maze3d_designs("test").designs if designs is None else np.asarray(designs)
    if designs.ndim != 3 or designs.shape[1:] != (world_config.design_size, world_config.design_size):
        raise AnlError(f"expected (N, {world_config.design_size}, {world_config.design_size}) designs, "
                       f"got shape {designs.shape}")
    bank = make_texture_bank(texture_seed)
    return [
        build_world(design, world_config, bank, landmarks, split,
                    np.random.default_rng((TEST_WORLD_SEED, landmarks, index)))
        for index, design in enumerate(designs)
    ]


def test_episodes(worlds: list[World], count: int | None = None, seed: int = 0,
                  agent_radius: float = AGENT_RADIUS) -> EpisodeStarts:
    """Episodes 0..count-1 (default 50 per world) on the worlds: world e % N, seeded start."""
    count = EPISODES_PER_WORLD * len(worlds) if count is None else count
    if not worlds or count < 1:
        raise AnlError(f"need at least one world and one episode, got {len(worlds)} worlds and {count} episodes")
    episode_ids = np.arange(count, dtype=np.int64)
    world_index = episode_ids % len(worlds)
    starts = np.empty((count, POSE_COLUMNS))
    entropy = np.random.SeedSequence((TEST_START_SEED, seed)).entropy
    for episode, world in zip(episode_ids, world_index):
        rng = np.random.default_rng(np.random.SeedSequence(entropy, spawn_key=(int(episode),)))
        position, orientation = random_start(worlds[world], agent_radius, rng)
        starts[episode] = (*position, orientation)
    return EpisodeStarts(episode_ids=episode_ids, world_index=world_index, starts=starts)


def test_episode_set(
    split: str,
    landmarks: int,
    designs: np.ndarray | None = None,
    count: int | None = None,
    seed: int = 0,
) -> EpisodeSet:
    """The test episodes of (split, K) as the evaluator takes them: the fixed worlds, the seeded
    starts (the same for every `seed`), and `seed` for the motion noise of each episode."""
    worlds = test_worlds(split, landmarks, designs)
    episodes = test_episodes(worlds, count)
    return EpisodeSet(tuple(worlds), episodes.episode_ids, episodes.world_index, episodes.starts, seed)


# Library functions named test_*: not for pytest to collect where a test imports them.
test_worlds.__test__ = False
test_episodes.__test__ = False
test_episode_set.__test__ = False
