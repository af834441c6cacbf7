"""The teachers the imitation phase can follow, by name (`anl train --teacher NAME`).

A teacher labels a batch of beliefs with the actions to imitate: the one it
takes (`planned`) and the sets of optimal and safe actions the loss accepts
(`anl_ti.methods.optimal_batch.TeacherLabels`). Which teachers an environment
kind takes is its spec's `teachers`.
"""
from dataclasses import replace

import numpy as np
import torch

from anl_ti.conventions import NUM_ACTIONS
from anl_ti.envs.specs import EnvSpec
from anl_ti.methods.aml import AMLConfig
from anl_ti.methods.aml3d import AML_SLOW_3D, ActiveMarkovLocalization3D
from anl_ti.methods.explore import explore_actions
from anl_ti.methods.optimal_batch import BatchOptimalPlanner, TeacherLabels, teacher_labels
from anl_ti.pipeline import Environment


def one_action_labels(planned: np.ndarray) -> TeacherLabels:
    """A teacher's (B,) int64 actions as labels whose optimal and safe sets are that one action each."""
    only = np.eye(NUM_ACTIONS, dtype=bool)[planned]  # (B, A)
    return TeacherLabels(planned, only, only)


class OptimalTeacher:
    """The exact planner on Maze2D's exact beliefs: every optimal and every safe action."""

    def __init__(self, planner_cache: int):
        self.planner = BatchOptimalPlanner(planner_cache)

    def labels(self, env: Environment, belief: torch.Tensor) -> TeacherLabels:
        steps_left = np.full(env.batch_size, env.config.episode_length - env.step_count)
        return teacher_labels(env.maps.numpy(), belief.numpy(), steps_left, self.planner)


class ExploreTeacher:
    """The scripted explore-then-turn strategy (anl_ti/methods/explore.py): its one action is the label."""

    def labels(self, env: Environment, belief: torch.Tensor) -> TeacherLabels:
        return one_action_labels(
            explore_actions(belief, env.maps, env.step_count, env.config.episode_length).numpy().astype(np.int64))


class AMLTeacher:
    """Generalised AML on the spec's state features (anl_ti/methods/aml3d.py), planning afresh at every step:
    the student's own moves leave a plan behind, so only its first action is ever the label. Its episodes'
    tie-breaks are drawn from `seed` and a running episode count."""

    def __init__(self, spec: EnvSpec, config: AMLConfig, seed: int):
        source = spec.make_state_features()
        self.method = ActiveMarkovLocalization3D(replace(config, greedy=1), source.build, "aml-teacher", source.setting)
        self.seed = seed
        self.episodes = 0

    def labels(self, env: Environment, belief: torch.Tensor) -> TeacherLabels:
        if env.step_count == 0:  # a new batch of episodes, on new worlds
            self.method.begin(env, np.arange(self.episodes, self.episodes + env.batch_size), self.seed)
            self.episodes += env.batch_size
        return one_action_labels(self.method.act(env, None, belief, {}).numpy().astype(np.int64))


# Each teacher from the env kind's spec, the Python planners' cache size (ImitationConfig.planner_cache, the
# planner's only) and the worker's seed (AML's tie-breaks).
TEACHERS = {
    "optimal": lambda spec, planner_cache, seed: OptimalTeacher(planner_cache),
    "explore": lambda spec, planner_cache, seed: ExploreTeacher(),
    "aml-slow": lambda spec, planner_cache, seed: AMLTeacher(spec, AML_SLOW_3D, seed),
}


def build_teacher(name: str, spec: EnvSpec, planner_cache: int, seed: int):
    return TEACHERS[name](spec, planner_cache, seed)
