"""The Maze2D spec: depth sensor, one-hot depth perception, exact grid filter (fused), a 2D policy.

The policy's architecture is the one option (`Maze2DOptions.arch`): the original
layout (`policy2d`, anl_ti/models/policy2d.py) unless told, or one of
MAZE2D_ARCHITECTURES; a checkpoint names its own.
"""
from dataclasses import dataclass

from anl_ti.datasets import TrainingMazes, held_out_sets, load_test_set, validation_set
from anl_ti.envs.maze2d import Maze2D, Maze2DConfig
from anl_ti.envs.specs import EnvSpec
from anl_ti.filters.maze2d import FusedDepthFilter, Maze2DFilter
from anl_ti.errors import AnlError
from anl_ti.maze import load_maze_set
from anl_ti.metrics import certain_beliefs, maze2d_metrics
from anl_ti.models.hypotheses2d import ARCHITECTURE as HYPOTHESES_ARCHITECTURE, HypothesisPolicy2D
from anl_ti.models.policy2d import ARCHITECTURE as ORIGINAL_ARCHITECTURE, Policy2D
from anl_ti.perception.depth import DepthPerception


def make_maze2d(size: int, episode_length: int, batch_size: int) -> Maze2D:
    return Maze2D(Maze2DConfig(size=size, episode_length=episode_length), batch_size)


def load_mazes(path: str, size: int):
    return load_maze_set(path, expected_size=size)


def training_mazes(size: int, pool_size: int, validation_count: int, rng) -> TrainingMazes:
    return TrainingMazes(size, pool_size, held_out_sets(size, validation_count), rng)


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
        name="maze2d",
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
    )
