"""The pipeline's interfaces: environment -> perception -> filter -> policy -> action.

Every environment kind plugs its pieces in behind these protocols
(docs/architecture.md, "The pipeline"); the evaluator and the trainer see
nothing else. Shapes, for B environments on an H x W belief grid:

  observation  what the environment renders (Maze2D: (B,) int32 depth;
               Maze3D: (B, 60, 108, 3) uint8 frames)
  likelihood   (B, 4, H, W) float32, >= 0, 0 on wall cells
  belief       (B, 4, H, W) float32, sums to 1, 0 on wall cells
  maps         (B, H, W) uint8, 1 = wall
  true states  (B, 3) int64 row, col, orientation: the belief cell of each true pose
  actions      (B,) int, `anl_ti.conventions.Action`
  history      (B, HISTORY) int64, the last actions oldest first, NO_ACTION pads

Orientations and actions follow `anl_ti.conventions`; a flat state index is
o * H * W + row * W + col (`flat_state_index`).
"""
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import torch

from anl_ti.conventions import NUM_ACTIONS
from anl_ti.perception.known_map import PaperMap, Setting

HISTORY = 5  # the last actions the policy sees
NO_ACTION = NUM_ACTIONS  # the history's padding before the first action (the actions are 0..2)


@runtime_checkable
class Environment(Protocol):
    """B environments stepped together (world, sensor and motion; no belief)."""

    batch_size: int
    step_count: int  # actions taken since the reset
    config: Any  # has `episode_length`: the actions of an episode

    @property
    def maps(self) -> torch.Tensor:
        """(B, H, W) uint8 occupancy of the current worlds, 1 = wall."""

    def reset(self, seed: int | None = None, worlds: Any = None) -> Any:
        """Start B episodes (on the given worlds, or on drawn ones); returns the first observation."""

    def step(self, actions: torch.Tensor) -> tuple[Any, torch.Tensor, dict]:
        """Apply (B,) actions; returns (observation, done (B,) bool, info)."""

    def true_states(self) -> torch.Tensor:
        """(B, 3) int64 row, col, orientation: the belief cell each agent is in."""

    def known_map(self, setting: Setting) -> PaperMap:
        """What a perception of `setting` may know of the current worlds (anl_ti/perception/known_map.py):
        a PaperMap (paper) or a KnownWorld (known-world); never the environment itself."""


@runtime_checkable
class Perception(Protocol):
    """The perceptual model: an observation -> a likelihood over every state. It receives the known map
    of its declared setting, not the environment."""

    setting: Setting

    def begin(self, known: PaperMap) -> None:
        """Called after each reset that brings new worlds (e.g. to compute memory features once per world)."""

    def likelihood(self, observation: Any, known: PaperMap) -> torch.Tensor:
        """(B, 4, H, W) float32, >= 0, 0 on wall cells."""


@runtime_checkable
class SupportLikelihood(Protocol):
    """A perception that can leave states out: the likelihood on a support only (`PerceptionFilter`).
    Being one says that its likelihood rarely favours a state left out (SUPPORT_SHARE) that much."""

    def likelihood_on(self, observation: Any, known: PaperMap, support: torch.Tensor) -> torch.Tensor:
        """(B, 4, H, W) float32: the likelihood at the states of the (B, 4, H, W) bool `support`, 0 elsewhere."""


@runtime_checkable
class Filter(Protocol):
    """The Bayes filter on the belief grid."""

    def reset(self, env: Environment, likelihood: torch.Tensor) -> torch.Tensor:
        """The uniform prior over free cells and orientations, corrected by the first likelihood."""

    def step(self, belief: torch.Tensor, actions: torch.Tensor, likelihood: torch.Tensor, env: Environment) -> torch.Tensor:
        """Transition by the actions, then Bel = Bel_bar * Lik / Z; if Z == 0 the normalised likelihood,
        if that is 0 too the uniform prior. Never NaN; wall cells carry no mass."""


@runtime_checkable
class PredictCorrectFilter(Protocol):
    """A Filter whose step can be taken in its two halves, so that the likelihood can be asked for
    only where the predicted belief is (`PerceptionFilter`)."""

    def predict(self, belief: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """(B, 4, H, W) the predicted belief: the transition by the actions."""

    def update(self, belief_bar: torch.Tensor, likelihood: torch.Tensor) -> torch.Tensor:
        """The correction of a predicted belief: what `step` returns after its transition."""


# The likelihood is asked for only at the states whose predicted belief is at least this share of
# its peak: a state below it matters only if it matches the frame 1e12 times better than the peak
# does, which a perception declares unlikely by being a SupportLikelihood (render-lcn's is measured
# in anl_ti/perception/render.py). A state left out of one step is back in the next if the
# transition brings it mass.
SUPPORT_SHARE = 1e-12


def belief_support(belief_bar: torch.Tensor) -> torch.Tensor:
    """(B, 4, H, W) bool: the states of each predicted belief at or above SUPPORT_SHARE of its peak."""
    peak = belief_bar.flatten(1).amax(dim=1)  # (B,)
    return (belief_bar >= SUPPORT_SHARE * peak[:, None, None, None]) & (belief_bar > 0)


@dataclass(frozen=True)
class BeliefPeaks:
    """Each belief's largest mass and where it is."""

    value: torch.Tensor  # (B,) float32
    state: torch.Tensor  # (B,) int64 flat state index (the first of equal maxima)


def belief_peaks(belief: torch.Tensor) -> BeliefPeaks:
    """The peaks of (B, 4, H, W) beliefs."""
    value, state = belief.reshape(belief.shape[0], -1).max(dim=1)
    return BeliefPeaks(value, state)


@runtime_checkable
class BeliefUpdater(Protocol):
    """Perception and filter as the evaluator and the trainer drive them: observations in, beliefs out.

    `PerceptionFilter` composes any Perception with any Filter; an environment
    kind may give a fused one instead (Maze2D: `anl_ti.filters.maze2d.FusedDepthFilter`),
    which must give the same beliefs. `setting` is what its perception knows of the map.
    """

    setting: Setting

    def reset(self, env: Environment, observation: Any) -> torch.Tensor:
        """The belief after the first observation of fresh episodes."""

    def step(self, belief: torch.Tensor, actions: torch.Tensor, observation: Any, env: Environment) -> torch.Tensor:
        """The belief after `actions` and the observation they brought."""

    def peaks(self, belief: torch.Tensor) -> BeliefPeaks:
        """The peaks of a belief this updater returned (a fused one may know them already)."""

    def refresh(self, env: Environment) -> None:
        """At the start of every rollout after an episode's first: recompute what is per world from the
        model's current weights (a perception being trained); nothing for a fixed one."""


class PerceptionFilter:
    """A BeliefUpdater made of a Perception and a Filter.

    Where the perception is a SupportLikelihood and the filter a PredictCorrectFilter, a step
    predicts first and asks for the likelihood on the predicted belief's support only
    (`belief_support`): the belief the whole likelihood gives but for the states under
    SUPPORT_SHARE of the peak, which get none, for a fraction of the likelihood's cost once the
    belief has narrowed.

    The perception sees the known map of its own setting, built at each reset (`Environment.known_map`)."""

    def __init__(self, perception: Perception, belief_filter: Filter):
        self.perception = perception
        self.filter = belief_filter
        self.known: PaperMap | None = None  # the known map of the episodes since the last reset

    @property
    def setting(self) -> Setting:
        return self.perception.setting

    def reset(self, env: Environment, observation: Any) -> torch.Tensor:
        self.known = env.known_map(self.perception.setting)
        self.perception.begin(self.known)
        return self.filter.reset(env, self.perception.likelihood(observation, self.known))

    def step(self, belief: torch.Tensor, actions: torch.Tensor, observation: Any, env: Environment) -> torch.Tensor:
        if isinstance(self.perception, SupportLikelihood) and isinstance(self.filter, PredictCorrectFilter):
            belief_bar = self.filter.predict(belief, actions)
            likelihood = self.perception.likelihood_on(observation, self.known, belief_support(belief_bar))
            return self.filter.update(belief_bar, likelihood)
        return self.filter.step(belief, actions, self.perception.likelihood(observation, self.known), env)

    def peaks(self, belief: torch.Tensor) -> BeliefPeaks:
        return belief_peaks(belief)

    def refresh(self, env: Environment) -> None:
        """A fixed perception keeps what begin() computed."""


class TrainedPerceptionFilter(PerceptionFilter):
    """A PerceptionFilter whose perception is being trained through the belief: every rollout
    recomputes the per-world part (memory features) with the current weights, so that each
    backward pass has a graph of its own."""

    def refresh(self, env: Environment) -> None:
        self.perception.begin(self.known)


@dataclass(frozen=True)
class PolicyInputs:
    """What the policy sees at one step, batched."""

    belief: torch.Tensor  # (B, 4, H, W) float32
    maps: torch.Tensor  # (B, H, W) uint8, 1 = wall
    history: torch.Tensor  # (B, HISTORY) int64, oldest first, NO_ACTION pads
    observation: torch.Tensor  # (B, ...) the observation features (Maze2D: the (B,) depth)
    time_step: torch.Tensor  # (B,) int64, 1..L: the number of the action to choose


@runtime_checkable
class Policy(Protocol):
    """Actor-critic: (belief, map, history, observation features, time) -> (logits (B, 3), value (B, 1))."""

    def __call__(
        self, belief: torch.Tensor, maps: torch.Tensor, history: torch.Tensor, observation: torch.Tensor,
        time_step: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        ...


def start_history(batch_size: int) -> torch.Tensor:
    """(B, HISTORY) action history at an episode's start: all padding."""
    return torch.full((batch_size, HISTORY), NO_ACTION, dtype=torch.long)


def push_history(history: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """Drop the oldest action and append `actions` (B,) as the newest."""
    return torch.cat([history[:, 1:], actions.to(torch.long).unsqueeze(1)], dim=1)


def policy_inputs(env: Environment, belief: torch.Tensor, observation: torch.Tensor, history: torch.Tensor) -> PolicyInputs:
    """The policy's inputs for the action about to be taken in `env`."""
    time_step = torch.full((env.batch_size,), env.step_count + 1, dtype=torch.long)  # (B,)
    return PolicyInputs(belief, env.maps, history, observation, time_step)


def run_policy(policy: Policy, inputs: PolicyInputs) -> tuple[torch.Tensor, torch.Tensor]:
    """The one place the policy is called: (logits (B, 3), value (B, 1))."""
    return policy(inputs.belief, inputs.maps, inputs.history, inputs.observation, inputs.time_step)


@runtime_checkable
class Method(Protocol):
    """A localization method, as the evaluator runs it."""

    name: str
    setting: Setting  # what it knows of the map itself, beyond its updater's perception (AML 3D's world model)

    def begin(self, env: Environment, episode_ids, seed: int) -> None:
        """Called once per batch of fresh episodes with their global indices (B,) int64; draw randomness
        with `anl_ti.rng` from (seed, episode id) so that results do not depend on the batching."""

    def act(self, env: Environment, observation: Any, belief: torch.Tensor, info: dict) -> torch.Tensor:
        """(B,) int32 actions; `info` is the environment's last step info ({} before the first action)."""


def flat_state_index(states: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """(B, 3) row, col, orientation -> (B,) the flat index o*H*W + row*W + col."""
    return (states[:, 2] * height + states[:, 0]) * width + states[:, 1]
