"""Maze2D: B grid mazes with depth observations and an exact Bayes filter.

One `step` is one launch of `kernels.filter2d.filter_step` for all B
environments. Episodes have a fixed length L: the first observation updates
the uniform prior at `reset`, then L actions each bring an observation and an
update, and the belief after the L-th is judged (DESIGN, Models).
"""
from dataclasses import dataclass

import numpy as np
import torch

from anl_ti.conventions import CERTAIN_THRESHOLD, FREE, NUM_ORIENTATIONS
from anl_ti.errors import AnlError
from anl_ti.maze import GENERATORS, POSE_COLUMNS, MazeSet, has_wall_border, random_design, random_start
from kernels import filter2d


MIN_GRID = 3  # a wall border around at least one free cell


@dataclass(frozen=True)
class Maze2DConfig:
    size: int = 7  # m: the map and the belief are m x m
    episode_length: int = 15  # L actions after the first observation
    generator: str = "eller"  # for mazes drawn at reset when none are given

    def __post_init__(self):
        # Any grid with a wall border works; only drawn mazes need an odd size.
        if self.size < MIN_GRID:
            raise AnlError(f"grid size must be at least {MIN_GRID}, got {self.size}")
        if self.episode_length < 1:
            raise AnlError(f"episode length must be positive, got {self.episode_length}")
        if self.generator not in GENERATORS:
            raise AnlError(f"unknown maze generator '{self.generator}'")


def uniform_prior(designs: torch.Tensor) -> torch.Tensor:
    """Uniform belief over the free cells, all orientations."""
    free = (designs == FREE).to(torch.float32)  # (B, H, W)
    prior = free.unsqueeze(1).expand(-1, NUM_ORIENTATIONS, -1, -1).contiguous()  # (B, O, H, W)
    return prior / prior.sum(dim=(1, 2, 3), keepdim=True)


def flat_state_index(poses: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """(B, 3) row, col, orientation -> the flat index o*H*W + row*W + col."""
    return (poses[:, 2] * height + poses[:, 0]) * width + poses[:, 1]


def episode_rngs(seed: int | None, count: int) -> list[np.random.Generator]:
    """One independent generator per environment, so episode b does not depend on B."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(count)]


class Maze2D:
    """B Maze2D environments stepped together.

    The belief returned by `reset` and `step` is the environment's own buffer:
    it stays valid until the next `step`; clone it to keep it longer.
    """

    def __init__(self, config: Maze2DConfig, batch_size: int):
        if batch_size < 1:
            raise AnlError(f"batch size must be positive, got {batch_size}")
        self.config = config
        self.batch_size = batch_size
        m = config.size
        self.designs = torch.zeros(batch_size, m, m, dtype=torch.uint8)  # (B, H, W)
        self.depths = torch.zeros(batch_size, NUM_ORIENTATIONS, m, m, dtype=torch.uint8)  # (B, O, H, W)
        # Each environment's states sorted by (depth, orientation), for the fused step.
        self._depth_order = torch.zeros(batch_size, NUM_ORIENTATIONS * m * m, dtype=torch.int32)
        self._depth_offsets = torch.zeros(batch_size, filter2d.depth_index_slots(m, m), dtype=torch.int32)
        self.poses = torch.zeros(batch_size, POSE_COLUMNS, dtype=torch.int32)  # (B, 3) row, col, orientation
        self._beliefs = [torch.zeros(batch_size, NUM_ORIENTATIONS, m, m) for _ in range(2)]  # 2 x (B, O, H, W)
        self._current = 0
        # Per buffer: the depth whose states alone may be non-zero in it (see filter_step).
        self._stale_depths = [torch.full((batch_size,), filter2d.UNKNOWN_SUPPORT, dtype=torch.int32) for _ in range(2)]
        self.observation = torch.zeros(batch_size, dtype=torch.int32)  # (B,) depth
        self.belief_max = torch.zeros(batch_size)  # (B,)
        self.belief_argmax = torch.zeros(batch_size, dtype=torch.int32)  # (B,) flat state index
        self.step_count = 0
        self._rngs: list[np.random.Generator] | None = None  # made on the first draw of mazes

    @property
    def belief(self) -> torch.Tensor:
        return self._beliefs[self._current]  # (B, O, H, W)

    def reset(self, seed: int | None = None, mazes: MazeSet | None = None):
        """Start B episodes: on the given (design, start) pairs, or on fresh mazes
        drawn from each environment's own generator. Returns (observation, belief, info)."""
        if seed is not None or (mazes is None and self._rngs is None):
            self._rngs = episode_rngs(seed, self.batch_size)
        if mazes is None:
            mazes = self._draw_mazes()
        if len(mazes) != self.batch_size or mazes.size != self.config.size:
            raise AnlError(
                f"expected {self.batch_size} mazes of size {self.config.size}, got {len(mazes)} of size {mazes.size}"
            )
        m = self.config.size
        if not has_wall_border(mazes.designs):
            raise AnlError("every maze needs a solid wall border")
        self.designs.copy_(torch.from_numpy(mazes.designs))
        self.poses.copy_(torch.from_numpy(mazes.starts.astype(np.int32)))
        self.index_depths()
        prior = self._beliefs[1 - self._current]
        prior.copy_(uniform_prior(self.designs))
        for stale in self._stale_depths:
            stale.fill_(filter2d.UNKNOWN_SUPPORT)
        no_action = torch.zeros(self.batch_size, dtype=torch.int32)
        self._filter_step(prior, no_action, move=False)
        self.step_count = 0
        return self.observation, self.belief, self._info()

    def step(self, actions: torch.Tensor):
        """Apply (B,) actions. Returns (observation, belief, reward, done, info)."""
        if self.step_count >= self.config.episode_length:
            raise AnlError("the episode is over: call reset() first")
        actions = torch.as_tensor(actions, dtype=torch.int32).contiguous()  # (B,)
        previous = self.belief
        self._current = 1 - self._current
        self._filter_step(previous, actions, move=True)
        self.step_count += 1
        info = self._info()
        done = self.step_count == self.config.episode_length
        reward = self.belief_max.clone()
        if done:
            reward += info["accurate"].to(torch.float32)
        dones = torch.full((self.batch_size,), done, dtype=torch.bool)
        return self.observation, self.belief, reward, dones, info

    def index_depths(self) -> None:
        """Depth maps and the (depth, orientation) index of the current designs."""
        m = self.config.size
        filter2d.depth_maps(self.designs.view(-1), self.depths.view(-1), self.batch_size, m, m)
        filter2d.depth_index(
            self.depths.view(-1), self._depth_order.view(-1), self._depth_offsets.view(-1),
            self._depth_order.shape[1], self._depth_offsets.shape[1],
        )

    def _filter_step(self, previous: torch.Tensor, actions: torch.Tensor, move: bool) -> None:
        m = self.config.size
        filter2d.filter_step(
            self.designs.view(-1), self._depth_order.view(-1), self._depth_offsets.view(-1),
            previous.view(-1), actions, self.poses.view(-1), self.belief.view(-1), self.observation,
            self.belief_max, self.belief_argmax, self._stale_depths[self._current], m, m, move,
        )

    def _info(self) -> dict:
        m = self.config.size
        certain = self.belief_max >= CERTAIN_THRESHOLD
        on_true_pose = self.belief_argmax == flat_state_index(self.poses, m, m)
        return {
            "pose": self.poses.clone(),  # (B, 3) row, col, orientation
            "step": self.step_count,
            "certain": certain,  # (B,)
            "argmax_correct": on_true_pose,  # (B,)
            "accurate": certain & on_true_pose,  # (B,) the Maze2D metric
        }

    def _draw_mazes(self) -> MazeSet:
        m = self.config.size
        designs = np.stack([random_design(m, self.config.generator, rng) for rng in self._rngs])
        starts = np.stack([random_start(design, rng) for design, rng in zip(designs, self._rngs)])
        return MazeSet(designs, starts)
