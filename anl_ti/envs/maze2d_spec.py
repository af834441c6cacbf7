"""The Maze2D spec: depth sensor, one-hot depth perception, exact grid filter (fused), a 2D policy.

The policy's architecture is the one option (`Maze2DOptions.arch`): the original
layout (`policy2d`, anl_ti/models/policy2d.py) unless told, or one of
MAZE2D_ARCHITECTURES; a checkpoint names its own.
"""
from dataclasses import dataclass

import numpy as np

from anl_ti import limits
from anl_ti.datasets import TrainingMazes, held_out_sets, load_test_set, validation_set
from anl_ti.envs.maze2d import Maze2D, Maze2DConfig
from anl_ti.envs.specs import EnvSpec, GymKind
from anl_ti.filters.maze2d import FusedDepthFilter, Maze2DFilter
from anl_ti.errors import AnlError
from anl_ti.maze import MazeSet, load_maze_set
from anl_ti.metrics import certain_beliefs, maze2d_metrics
from anl_ti.models.checkpoint import shipped_path
from anl_ti.models.hypotheses2d import ARCHITECTURE as HYPOTHESES_ARCHITECTURE, HypothesisPolicy2D
from anl_ti.models.policy2d import ARCHITECTURE as ORIGINAL_ARCHITECTURE, Policy2D
from anl_ti.perception.depth import DepthPerception


def make_maze2d(size: int, episode_length: int, batch_size: int) -> Maze2D:
    return Maze2D(Maze2DConfig(size=size, episode_length=episode_length), batch_size)


def load_mazes(path: str, size: int):
    return load_maze_set(path, expected_size=size)


def training_mazes(size: int, pool_size: int, validation_count: int, rng) -> TrainingMazes:
    return TrainingMazes(size, pool_size, held_out_sets(size, validation_count), rng)


NAME = "maze2d"
DEFAULT_SIZE, DEFAULT_EPISODE_LENGTH = 7, 15  # what the commands take where -m and -l are not given


def policy_file(size: int, episode_length: int) -> str:
    """The file a policy of m x m mazes and L actions is saved as, and shipped under (checkpoints/)."""
    return f"{NAME}-m{size}-l{episode_length}.pt"


def shipped_policy(size: int, episode_length: int):
    return shipped_path(policy_file(size, episode_length))


def missing_policy(size: int, episode_length: int) -> str:
    return f"no shipped {NAME} checkpoint for m={size} l={episode_length}"


def depth_bounds(size: int) -> tuple:
    """One observation for Gymnasium: the depth ahead, 1..size cells (0 before the first)."""
    return 0, size, (), np.int32


def is_maze_set(worlds) -> bool:
    return isinstance(worlds, MazeSet)


def gym_spec(size: int = DEFAULT_SIZE) -> tuple[EnvSpec, int]:
    """anl/Maze2D-v0's options: the map side, odd, in the command line's range."""
    if isinstance(size, (bool, np.bool_)) or not isinstance(size, (int, np.integer)) or not (
            limits.MAZE_SIZE_MIN <= size <= limits.MAZE_SIZE_MAX):
        raise AnlError(f"size must be an integer in {limits.MAZE_SIZE_MIN}..{limits.MAZE_SIZE_MAX}, got {size!r}")
    if size % 2 == 0:
        raise AnlError(f"size must be odd (a maze's walls and cells alternate), got {size}")
    return spec(Maze2DOptions()), int(size)


def train_options(given: dict) -> tuple:
    """`anl train maze2d --arch NAME`: the policy's architecture, where another than the default is asked."""
    arch = given.get("arch")
    return () if arch in (None, ORIGINAL_ARCHITECTURE) else (("arch", arch),)


MAZE2D_ARCHITECTURES = {ORIGINAL_ARCHITECTURE: Policy2D, HYPOTHESES_ARCHITECTURE: HypothesisPolicy2D}


@dataclass(frozen=True)
class Maze2DOptions:
    arch: str = ORIGINAL_ARCHITECTURE  # the policy's architecture, a key of MAZE2D_ARCHITECTURES

    def __post_init__(self):
        if self.arch not in MAZE2D_ARCHITECTURES:
            raise AnlError(f"unknown architecture '{self.arch}' (choose from {', '.join(MAZE2D_ARCHITECTURES)})")


Options = Maze2DOptions  # the registry's name for a kind's options


def spec(options: Maze2DOptions) -> EnvSpec:
    return EnvSpec(
        name=NAME,
        make_env=make_maze2d,
        test_worlds=load_test_set,
        load_worlds=load_mazes,
        make_perception=DepthPerception,
        make_filter=Maze2DFilter,
        make_updater=FusedDepthFilter,
        architecture=options.arch,
        build_policy=MAZE2D_ARCHITECTURES[options.arch],
        metrics=maze2d_metrics,
        reported_metrics=("acc", "acc_argmax"),
        settled=certain_beliefs,
        training_worlds=training_mazes,
        validation_worlds=validation_set,
        teachers=("optimal",),
        policy_builders=tuple(MAZE2D_ARCHITECTURES.items()),
        default_size=DEFAULT_SIZE,
        default_episode_length=DEFAULT_EPISODE_LENGTH,
        train_flags=("arch",),
        train_options=train_options,
        policy_file=policy_file,
        shipped_policy=shipped_policy,
        missing_policy=missing_policy,
        table="anl_ti.table",
        gym=GymKind("anl/Maze2D-v0", gym_spec, depth_bounds, is_maze_set, "a MazeSet (anl_ti.maze)"),
    )
