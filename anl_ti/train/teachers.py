"""The teachers the imitation phase can follow, by name (`anl train --teacher NAME`).

A teacher labels a batch of beliefs with the actions to imitate: the one it
takes (`planned`) and the sets of optimal and safe actions the loss accepts
(`anl_ti.methods.optimal_batch.TeacherLabels`). Which teachers an environment
kind takes is its spec's `teachers`.
"""
import numpy as np
import torch

from anl_ti.conventions import NUM_ACTIONS
from anl_ti.methods.explore import explore_actions
from anl_ti.methods.optimal_batch import BatchOptimalPlanner, TeacherLabels, teacher_labels
from anl_ti.pipeline import Environment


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
        planned = explore_actions(belief, env.maps, env.step_count, env.config.episode_length).numpy().astype(np.int64)
        only = np.eye(NUM_ACTIONS, dtype=bool)[planned]  # (B, A)
        return TeacherLabels(planned, only, only)


# Each teacher from the Python planners' cache size (ImitationConfig.planner_cache), which only the planner uses.
TEACHERS = {"optimal": OptimalTeacher, "explore": lambda planner_cache: ExploreTeacher()}


def build_teacher(name: str, planner_cache: int):
    return TEACHERS[name](planner_cache)
