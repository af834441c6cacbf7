"""Generalised Active Markov Localization: the Bayes filter with planned actions.

A method (`anl_ti.pipeline.Method`); it plans on the Maze2D world model
built from the environment's depth maps (`env.depths`).
"""
from dataclasses import dataclass

import numpy as np
import torch

from anl_ti.conventions import NUM_ACTIONS
from anl_ti.errors import AnlError
from anl_ti.methods.aml_planner import PlannerConfig, depth_world, plan
from anl_ti.perception.known_map import Setting
from anl_ti.rng import episode_integers, episode_uniforms


TIE_BREAKS = ("lookahead", "random")


@dataclass(frozen=True)
class AMLConfig:
    """Generalised Active Markov Localization (paper, Baselines)."""

    lookahead: int  # n_l: length of the planned action sequences
    greedy: int  # n_g: actions taken from a plan before re-planning
    max_states: int  # n_m: random actions until at most this many candidate states
    # A candidate state has more mass than this. Exact 2D beliefs have no mass
    # below 1 / (4 H W) (> 5e-4 on 21 x 21), so every state still possible counts.
    threshold: float = 1e-5
    # How ties among the best sequences are broken: "lookahead" by each one's
    # best one-action extension, then at random; "random" at random only.
    ties: str = "lookahead"

    def __post_init__(self):
        if self.lookahead < 1:
            raise AnlError(f"look-ahead must be at least 1, got {self.lookahead}")
        if not 1 <= self.greedy <= self.lookahead:
            raise AnlError(f"greediness must be between 1 and the look-ahead ({self.lookahead}), got {self.greedy}")
        if self.max_states < 1:
            raise AnlError(f"max states must be at least 1, got {self.max_states}")
        if not 0.0 <= self.threshold < 1.0:
            raise AnlError(f"candidate threshold must be in [0, 1), got {self.threshold}")
        if self.ties not in TIE_BREAKS:
            raise AnlError(f"ties must be one of {', '.join(TIE_BREAKS)}, got '{self.ties}'")


AML_FAST = AMLConfig(lookahead=1, greedy=1, max_states=5)
AML_SLOW = AMLConfig(lookahead=5, greedy=1, max_states=10)

_RANDOM_STREAM = 0
_TIE_STREAM = 1


class ActiveMarkovLocalization:
    """The Bayes filter with actions that maximise the expected entropy reduction.

    While the belief has more than n_m candidate states the actions are random
    (as Markov Localization's); then every step without a plan in hand plans
    the best sequence of min(n_l, steps left) actions (steps past the episode's
    end cannot help the judged belief) and takes its first n_g actions. Ties
    (frequent: often no sequence of n_l actions separates any hypotheses) are
    broken as `config.ties` says; see `anl_ti.methods.aml_planner.plan`. A belief
    with a single candidate is already localized: it takes random actions.
    """

    setting = Setting.PAPER  # plans on the depth tables of the map designs

    def __init__(self, config: AMLConfig, name: str = "aml"):
        self.config = config
        self.name = name

    def begin(self, env, episode_ids: np.ndarray, seed: int) -> None:
        length = env.config.episode_length
        actions = episode_integers(seed, episode_ids, length, NUM_ACTIONS, _RANDOM_STREAM)
        self._random = torch.from_numpy(actions.astype(np.int64))  # (B, L)
        self._tie_uniforms = torch.from_numpy(episode_uniforms(seed, episode_ids, length, _TIE_STREAM))  # (B, L)
        self._world = depth_world(env.depths)
        self._plans = torch.zeros(env.batch_size, self.config.lookahead, dtype=torch.int64)  # (B, n_l)
        self._next = torch.zeros(env.batch_size, dtype=torch.int64)  # (B,) position in the plan
        self._left = torch.zeros(env.batch_size, dtype=torch.int64)  # (B,) plan actions still to take

    def act(self, env, observation, belief, info) -> torch.Tensor:
        step = env.step_count
        flat = belief.reshape(env.batch_size, -1)  # (B, S)
        count = (flat > self.config.threshold).sum(dim=1)  # (B,)
        active = (count > 1) & (count <= self.config.max_states)
        replan = (active & (self._left == 0)).nonzero().squeeze(1)
        if len(replan):
            steps_left = env.config.episode_length - step
            horizon = min(self.config.lookahead, steps_left)
            # An extension past the episode's end cannot change the judged belief.
            extend = self.config.ties == "lookahead" and horizon < steps_left
            planner = PlannerConfig(horizon=horizon, threshold=self.config.threshold, extend_ties=extend)
            sequences = plan(self._world, replan, flat[replan], self._tie_uniforms[replan, step], planner)
            self._plans[replan, :horizon] = sequences
            self._next[replan] = 0
            self._left[replan] = min(self.config.greedy, horizon)
        following = active & (self._left > 0)  # (B,)
        # A finished plan's position points past its end; those rows are not followed.
        position = self._next.clamp(max=self.config.lookahead - 1)
        planned = self._plans.gather(1, position.unsqueeze(1)).squeeze(1)  # (B,)
        actions = torch.where(following, planned, self._random[:, step])
        self._next += following
        self._left -= following.to(torch.int64)
        return actions.to(torch.int32)
