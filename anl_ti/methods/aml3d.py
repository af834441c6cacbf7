"""Generalised Active Markov Localization with continuous observations (Maze3D, the office).

The hypotheses are the belief's n_m most probable states, their masses
renormalised (a belief built from continuous likelihoods is never on exactly
n_m states, so there is no random phase as in Maze2D). Under the world model
each hypothesis follows one deterministic path: turns are exact and FORWARD
moves one cell unless that cell is a wall (the mode of the motion model). At
every step of a sequence a hypothesis brings the observation the perceptual
model predicts at its state: a unit feature vector per state
(`StateFeatures.features`). Given that hypothesis i is true, hypothesis j's
likelihood at each step is the perception's own map from the cosine similarity
of the two predicted features to a likelihood, so the posterior after the
sequence is p(j | i) ~ w_j prod_t L(cos(f_i(t), f_j(t))). Hypotheses that end on
the same state are one state of the posterior, so with P_i(j) the posterior mass
of j's final state,

    E[H] = -sum_i w_i sum_j p(j | i) log P_i(j).

The sequence of least expected entropy is planned and its first n_g actions
taken; ties (rare with continuous features) are broken at random with the
episode's own uniforms. Levels of the sequence tree are expanded from their
parents, so sequences that share a prefix share its states and likelihoods.
"""
from typing import Callable

import numpy as np
import torch

from anl_ti.conventions import NUM_ACTIONS, NUM_ORIENTATIONS, ORIENTATION_STEP, WALL, Action
from anl_ti.methods.aml import AMLConfig
from anl_ti.methods.aml_planner import least, pick_at_random, sequence_actions
from anl_ti.perception.known_map import Setting
from anl_ti.perception.state_features import SETTING as STATE_FEATURES_SETTING, StateFeatures
from anl_ti.rng import episode_uniforms

# Largest (environments x sequences x hypotheses x feature size) gathered at once.
MAX_PLAN_ELEMENTS = 1 << 23
_TIE_STREAM = 1  # the same stream as Maze2D AML's tie-breaks
# The paper's 3D settings: AML (Slow) looks 3 actions ahead and takes 3 (n_l = n_g = 3, n_m = 10).
AML_SLOW_3D = AMLConfig(lookahead=3, greedy=3, max_states=10)


def grid_successors(maps: torch.Tensor) -> torch.Tensor:
    """(B, H, W) uint8 occupancy -> (B, S, A) int64 successor of every flat state under every action:
    turns roll the orientation, FORWARD moves one cell unless that cell is a wall or off the grid."""
    batch, height, width = maps.shape
    cells = height * width
    states = torch.arange(NUM_ORIENTATIONS * cells).reshape(NUM_ORIENTATIONS, height, width)  # (O, H, W)
    orientation, cell = states // cells, states % cells
    rows, cols = cell // width, cell % width
    left = ((orientation + 1) % NUM_ORIENTATIONS) * cells + cell
    right = ((orientation - 1) % NUM_ORIENTATIONS) * cells + cell
    step = torch.tensor(ORIENTATION_STEP)  # (O, 2) d_row, d_col
    next_rows, next_cols = rows + step[orientation, 0], cols + step[orientation, 1]
    inside = (next_rows >= 0) & (next_rows < height) & (next_cols >= 0) & (next_cols < width)
    ahead = (next_rows.clamp(0, height - 1) * width + next_cols.clamp(0, width - 1)).reshape(-1)  # (S,)
    ahead_free = inside.reshape(-1) & (maps.reshape(batch, cells)[:, ahead] != WALL)  # (B, S)
    forward = torch.where(ahead_free, (orientation * cells).reshape(-1) + ahead, states.reshape(-1))  # (B, S)
    by_action = {Action.TURN_LEFT: left.reshape(1, -1).expand(batch, -1),
                 Action.TURN_RIGHT: right.reshape(1, -1).expand(batch, -1), Action.FORWARD: forward}
    return torch.stack([by_action[a] for a in Action], dim=-1).contiguous()  # (B, S, A)


def hypotheses(belief: torch.Tensor, count: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(P, S) beliefs -> the `count` most probable states (P, K) and their renormalised masses (P, K)
    in float64; states without mass keep weight 0."""
    mass, states = belief.topk(min(count, belief.shape[1]), dim=1)
    weights = mass.to(torch.float64).clamp(min=0)
    return states, weights / weights.sum(dim=1, keepdim=True).clamp(min=torch.finfo(torch.float64).tiny)


def expected_entropies(
    successors: torch.Tensor, features: StateFeatures, env_rows: torch.Tensor, states: torch.Tensor,
    weights: torch.Tensor, horizon: int,
) -> torch.Tensor:
    """(P, A^horizon) float64 expected entropy after every action sequence (index sum_i a_i A^(d-1-i),
    first action most significant) for the environments `env_rows` (P,) with hypotheses `states` (P, K)
    of masses `weights` (P, K)."""
    rows, count = states.shape
    table = successors[env_rows]  # (P, S, A)
    current = states.reshape(rows, 1, count)  # (P, N=1, K)
    log_likelihood = torch.zeros(rows, 1, count, count, dtype=torch.float64)  # (P, N, K true, K hypothesis)
    for _ in range(horizon):
        nodes = current.shape[1]
        # Children in sequence order: child n*A + a follows node n by action a.
        flat = current.reshape(rows, -1)  # (P, N*K)
        child = torch.stack([table[..., a].gather(1, flat).reshape(rows, nodes, count) for a in range(NUM_ACTIONS)],
                            dim=2)  # (P, N, A, K)
        current = child.reshape(rows, nodes * NUM_ACTIONS, count)  # (P, N*A, K)
        seen = features.of_states(env_rows, current.reshape(rows, -1)).reshape(rows, nodes * NUM_ACTIONS, count, -1)
        log_likelihood = log_likelihood.repeat_interleave(NUM_ACTIONS, dim=1) + features.pairs(seen).double()
    log_weights = torch.log(weights.clamp(min=torch.finfo(torch.float64).tiny))  # (P, K)
    posterior = torch.softmax(log_likelihood + log_weights[:, None, None, :], dim=3)  # (P, N, K, K) p(j | i)
    same_state = current.unsqueeze(3) == current.unsqueeze(2)  # (P, N, K, K) j and j' end on one state
    state_mass = (posterior.unsqueeze(3) * same_state.unsqueeze(2)).sum(dim=4)  # (P, N, K i, K j): P_i(j)
    entropy = -(posterior * torch.log(state_mass.clamp(min=torch.finfo(torch.float64).tiny))).sum(dim=3)  # (P, N, K)
    return (entropy * weights[:, None, :]).sum(dim=2)  # (P, N)


def plan(
    successors: torch.Tensor, features: StateFeatures, env_rows: torch.Tensor, belief: torch.Tensor,
    uniforms: torch.Tensor, count: int, horizon: int,
) -> torch.Tensor:
    """(P, horizon) int64: the sequence of least expected entropy over the `count` most probable states
    of each belief (P, S); ties broken by `uniforms` (P,). Chunks of environments keep the gathered
    features under MAX_PLAN_ELEMENTS."""
    states, weights = hypotheses(belief, count)
    rows, kept = states.shape
    feature_size = features.features.shape[2]
    chunk = max(1, MAX_PLAN_ELEMENTS // (NUM_ACTIONS**horizon * kept * feature_size))
    chosen = []
    for begin in range(0, rows, chunk):
        part = slice(begin, begin + chunk)
        entropies = expected_entropies(successors, features, env_rows[part], states[part], weights[part], horizon)
        best = least(entropies, torch.ones_like(entropies, dtype=torch.bool))
        chosen.append(pick_at_random(best, uniforms[part]))
    return sequence_actions(torch.cat(chosen), horizon)


class ActiveMarkovLocalization3D:
    """The Bayes filter with the actions of least expected entropy under a perceptual model's features.

    `state_features(known)` gives the `StateFeatures` of a known world's current worlds (the
    perceptual model's prediction at every state); it is asked once per batch of episodes. That
    world model renders the world's views, so the method is of the known-world setting whatever
    perception its filter sees through.
    """

    def __init__(self, config: AMLConfig, state_features: Callable[[object], StateFeatures], name: str = "aml",
                 setting: Setting = STATE_FEATURES_SETTING):
        self.config = config
        self.state_features = state_features
        self.name = name
        self.setting = setting  # the known map the features come from

    def begin(self, env, episode_ids: np.ndarray, seed: int) -> None:
        length = env.config.episode_length
        self._uniforms = torch.from_numpy(episode_uniforms(seed, episode_ids, length, _TIE_STREAM))  # (B, L)
        self._successors = grid_successors(torch.as_tensor(env.maps))  # (B, S, A)
        self._features = self.state_features(env.known_map(self.setting))
        self._plans = torch.zeros(env.batch_size, self.config.lookahead, dtype=torch.int64)  # (B, n_l)
        self._next = torch.zeros(env.batch_size, dtype=torch.int64)  # (B,) position in the plan
        self._left = torch.zeros(env.batch_size, dtype=torch.int64)  # (B,) plan actions still to take

    def act(self, env, observation, belief, info) -> torch.Tensor:
        step = env.step_count
        replan = (self._left == 0).nonzero().squeeze(1)
        if len(replan):
            # Steps past the episode's end cannot change the judged belief.
            horizon = min(self.config.lookahead, env.config.episode_length - step)
            flat = belief.reshape(env.batch_size, -1)[replan]  # (P, S)
            sequences = plan(self._successors, self._features, replan, flat, self._uniforms[replan, step],
                             self.config.max_states, horizon)
            self._plans[replan, :horizon] = sequences
            self._next[replan] = 0
            self._left[replan] = min(self.config.greedy, horizon)
        actions = self._plans.gather(1, self._next.clamp(max=self.config.lookahead - 1).unsqueeze(1)).squeeze(1)
        self._next += 1
        self._left -= 1
        return actions.to(torch.int32)
