"""A warm start for the 3D perceptual model: the likelihood of the true state, supervised.

Before A3C trains policy and perception end to end, the perceptual CNN learns
what the likelihood map is for: from one frame, the interpolated likelihood
(anl_ti/perception/learned.py) should put its mass on the state the frame was
seen from. Each round builds one fresh training world (a training design,
textures and landmarks drawn from the seen split), renders its memory images
and `queries` frames at random poses, and takes a gradient step on the
cross-entropy of the normalised likelihood at the true states,

    loss = -mean_q log( L_q(true state) / sum_s L_q(s) ),

through the cosine similarity into the CNN, for the frames and the memory
images alike. `score` measures the same on fixed held-out poses: the mean log
posterior and the share of frames whose likelihood peaks on the true state.
"""
import time
from dataclasses import dataclass
from typing import Callable

import torch

from anl_ti.envs.registry import env_spec
from anl_ti.errors import AnlError
from anl_ti.models.perception3d import PerceptionCNN
from anl_ti.perception.learned import LearnedPerception
from anl_ti.pipeline import Environment, flat_state_index
from anl_ti.world.episodes import EpisodeSet

# Keeps the log finite where an interpolated likelihood is exactly 0 (a state no memory point reaches).
LOG_FLOOR = 1e-30


@dataclass(frozen=True)
class WarmupConfig:
    queries: int = 64  # frames per round, all in the round's world
    learning_rate: float = 1e-3
    minutes: float | None = None
    rounds: int | None = None
    seed: int = 0

    def __post_init__(self):
        if self.minutes is None and self.rounds is None:
            raise AnlError("give the warm start a budget: minutes or rounds")
        if self.queries < 1:
            raise AnlError(f"queries must be positive, got {self.queries}")


def likelihood_loss(likelihood: torch.Tensor, true_states: torch.Tensor) -> torch.Tensor:
    """Mean negative log of the normalised likelihood (B, 4, H, W) at the true states (B, 3)."""
    flat = likelihood.flatten(1)  # (B, S)
    height, width = likelihood.shape[2:]
    at_truth = flat.gather(1, flat_state_index(true_states, height, width).unsqueeze(1)).squeeze(1)  # (B,)
    return (flat.sum(dim=1).log() - at_truth.clamp_min(LOG_FLOOR).log()).mean()


def likelihood_figures(likelihood: torch.Tensor, true_states: torch.Tensor) -> dict[str, float]:
    """The mean log posterior of the true state and the share of likelihoods that peak on it."""
    height, width = likelihood.shape[2:]
    truth = flat_state_index(true_states, height, width)
    return {
        "log_posterior": -float(likelihood_loss(likelihood, true_states)),
        "top1": float((likelihood.flatten(1).argmax(dim=1) == truth).float().mean()),
    }


# The warm start looks at each episode's first frame only: one action is the shortest episode there is.
FIRST_FRAME_EPISODE = 1


def maze3d_env(batch_size: int, size: int, landmarks: int | None = None) -> Environment:
    """A Maze3D environment of B slots on the grid of side `size`, from its spec (the episodes bring their
    worlds; `landmarks` only names the spec's)."""
    options = {} if landmarks is None else {"landmarks": landmarks}
    return env_spec("maze3d", **options).make_env(size, FIRST_FRAME_EPISODE, batch_size)


def _likelihood_at(perception: LearnedPerception, env: Environment, episodes: EpisodeSet) -> tuple[torch.Tensor, torch.Tensor]:
    frames = env.reset(worlds=episodes)
    known = env.known_map(perception.setting)
    perception.begin(known)
    return perception.likelihood(frames, known), env.true_states()


def score(model: PerceptionCNN, episodes: EpisodeSet, landmarks: int) -> dict[str, float]:
    """The likelihood figures of `model` on the first frame of every episode of `episodes`."""
    env = maze3d_env(len(episodes), episodes.size, landmarks)
    with torch.no_grad():
        likelihood, true_states = _likelihood_at(LearnedPerception(model), env, episodes)
    return likelihood_figures(likelihood, true_states)


class WarmupRound:
    """The warm start's step on `model`, a PerceptionCNN or a DDP replica of one (anl_ti.train.data_parallel):
    each call trains on one draw of episodes (one world) and returns the loss and likelihood figures."""

    def __init__(self, model: PerceptionCNN, config: WarmupConfig, optimizer: torch.optim.Optimizer | None = None):
        self.optimizer = optimizer or torch.optim.Adam(model.parameters(), lr=config.learning_rate)
        self.queries = config.queries
        self.env = None  # made on the first draw, on its worlds' grid
        self.perception = LearnedPerception(model)

    def __call__(self, episodes: EpisodeSet) -> dict:
        if self.env is None:
            self.env = maze3d_env(self.queries, episodes.size)
        likelihood, true_states = _likelihood_at(self.perception, self.env, episodes)
        loss = likelihood_loss(likelihood, true_states)
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        return {"loss": float(loss.detach()), **likelihood_figures(likelihood.detach(), true_states)}


def warm_up(
    model: PerceptionCNN, config: WarmupConfig, draw: Callable[[int], EpisodeSet],
    report: Callable[[dict], None] | None = None, optimizer: torch.optim.Optimizer | None = None,
) -> dict:
    """Train `model` in place for the budget; `draw(count)` gives each round's episodes (one world).
    `report(figures)` after every round. Returns the rounds, seconds and the last round's figures."""
    train_round = WarmupRound(model, config, optimizer)
    start = time.perf_counter()
    rounds, figures = 0, {}
    while True:
        seconds = time.perf_counter() - start
        if (config.rounds is not None and rounds >= config.rounds) or (
                config.minutes is not None and seconds >= config.minutes * 60.0):
            break
        round_figures = train_round(draw(config.queries))
        rounds += 1
        figures = {"round": rounds, "seconds": time.perf_counter() - start, **round_figures}
        if report is not None:
            report(figures)
    return {"rounds": rounds, "seconds": time.perf_counter() - start, **figures}
