"""Maze2D: B grid mazes with an exact depth sensor and exact motion.

The environment is the world, the sensor and the motion only: `step` moves
every true pose and returns the depth each one observes, both read from the
depth maps made at `reset` (a few NumPy operations on (B,) arrays: cheaper
than a kernel launch). The belief is the agent's side: the
perception and filter of `anl_ti.envs.maze2d_spec`, whose fast path
(`anl_ti.filters.maze2d.FusedDepthFilter`) updates all B beliefs in one launch.
Episodes have a fixed length L: the first observation comes with `reset`,
then L actions each bring one (docs/architecture.md, "Episodes").
"""
from dataclasses import dataclass

import numpy as np
import torch

from anl_ti.conventions import BLOCKED_AHEAD_DEPTH, NUM_ORIENTATIONS, ORIENTATION_STEP, Action
from anl_ti.errors import AnlError
from anl_ti.maze import GENERATORS, MazeSet, has_wall_border, random_design, random_start
from anl_ti.perception.known_map import PaperMap, Setting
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


def episode_rngs(seed: int | None, count: int) -> list[np.random.Generator]:
    """One independent generator per environment, so episode b does not depend on B."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(count)]


def numbered_episode_rngs(seed: int | None, episode_ids: np.ndarray) -> list[np.random.Generator]:
    """Episode k's generator: the k-th child of the seed's SeedSequence (as `spawn` numbers them), so that
    episode k of a seed is the same in a batch of any size and at any place in it."""
    entropy = np.random.SeedSequence(seed).entropy
    return [np.random.default_rng(np.random.SeedSequence(entropy, spawn_key=(int(k),))) for k in episode_ids]


def successor_array(depths: np.ndarray) -> np.ndarray:
    """(..., O, H, W) depth maps -> (..., A, N) per action every flat state's successor (FORWARD stays where a
    wall is ahead)."""
    *batch, orientations, height, width = depths.shape
    states = np.broadcast_to(np.arange(orientations * height * width).reshape(orientations, height, width), depths.shape)
    ahead = np.array([d_row * width + d_col for d_row, d_col in ORIENTATION_STEP]).reshape(-1, 1, 1)  # (O, 1, 1)
    tables = {
        Action.TURN_LEFT: np.roll(states, -1, axis=-3),  # the state o + 1 sits where o was
        Action.TURN_RIGHT: np.roll(states, 1, axis=-3),
        Action.FORWARD: np.where(depths > BLOCKED_AHEAD_DEPTH, states + ahead, states),
    }
    return np.stack([tables[action].reshape(*batch, -1) for action in Action], axis=-2)


def state_shifts(height: int, width: int) -> torch.Tensor:
    """(O, A) int64: what each action adds to the flat state index o*H*W + row*W + col of a pose facing o
    (a turn moves it to the next or previous orientation plane, wrapping around; FORWARD one cell ahead,
    unless a wall is right there)."""
    plane = height * width
    shifts = torch.zeros(NUM_ORIENTATIONS, len(Action), dtype=torch.int64)
    for o, (d_row, d_col) in enumerate(ORIENTATION_STEP):
        shifts[o, Action.TURN_LEFT] = ((o + 1) % NUM_ORIENTATIONS - o) * plane
        shifts[o, Action.TURN_RIGHT] = ((o - 1) % NUM_ORIENTATIONS - o) * plane
        shifts[o, Action.FORWARD] = d_row * width + d_col
    return shifts


class Maze2D:
    """B Maze2D environments stepped together (an `anl_ti.pipeline.Environment`).

    The observation returned by `reset` and `step` is the environment's own
    (B,) int32 buffer: it stays valid until the next `step`.
    """

    def __init__(self, config: Maze2DConfig, batch_size: int):
        if batch_size < 1:
            raise AnlError(f"batch size must be positive, got {batch_size}")
        self.config = config
        self.batch_size = batch_size
        m = config.size
        states = NUM_ORIENTATIONS * m * m
        self.designs = torch.zeros(batch_size, m, m, dtype=torch.uint8)  # (B, H, W)
        # The depth every state would observe: the sensor model, read by the perception and the filter.
        self.depths = torch.zeros(batch_size, NUM_ORIENTATIONS, m, m, dtype=torch.uint8)  # (B, O, H, W)
        self.observation = torch.zeros(batch_size, dtype=torch.int32)  # (B,) depth
        self.step_count = 0
        # The motion runs in NumPy on views of these tensors: a few (B,) operations cost less there than
        # in torch, and less than a kernel launch. Each true pose is its flat state index o*H*W + row*W + col.
        self._states = np.zeros(batch_size, dtype=np.int64)  # (B,)
        self._observed = self.observation.numpy()  # (B,) the same memory
        self._flat_depths = self.depths.numpy().reshape(-1)  # (B * S,) the same memory
        self._plane = m * m
        self._env_offsets = np.arange(batch_size) * states  # (B,) of each env's states in the flat depth maps
        self._state_shifts = state_shifts(m, m).numpy()  # (O, A)
        orientation, row, col = np.unravel_index(np.arange(states), (NUM_ORIENTATIONS, m, m))
        self._pose_of_state = np.stack([row, col, orientation], axis=1)  # (S, 3): one lookup per step
        self._rngs: list[np.random.Generator] | None = None  # made on the first draw of mazes

    @property
    def maps(self) -> torch.Tensor:
        return self.designs  # (B, H, W) uint8, 1 = wall

    def reset(self, seed: int | None = None, worlds: MazeSet | None = None, episode_ids=None) -> torch.Tensor:
        """Start B episodes: on the given (design, start) pairs, or on fresh mazes
        drawn from each environment's own generator. A seed reseeds the generators: environment b
        gets episode `episode_ids[b]` of the seed (default b); without one they continue.
        Returns the (B,) depths observed."""
        if seed is not None:
            ids = np.arange(self.batch_size) if episode_ids is None else np.asarray(episode_ids, dtype=np.int64)
            if ids.shape != (self.batch_size,):
                raise AnlError(f"expected {self.batch_size} episode ids, got shape {ids.shape}")
            self._rngs = numbered_episode_rngs(seed, ids)
        elif episode_ids is not None:
            raise AnlError("episode ids select generators of a seed: pass seed= too")
        elif worlds is None and self._rngs is None:
            self._rngs = episode_rngs(None, self.batch_size)
        if worlds is None:
            worlds = self._draw_mazes()
        if len(worlds) != self.batch_size or worlds.size != self.config.size:
            raise AnlError(
                f"expected {self.batch_size} mazes of size {self.config.size}, got {len(worlds)} of size {worlds.size}"
            )
        m = self.config.size
        if not has_wall_border(worlds.designs):
            raise AnlError("every maze needs a solid wall border")
        self.designs.copy_(torch.from_numpy(worlds.designs))
        filter2d.depth_maps(self.designs.view(-1), self.depths.view(-1), self.batch_size, m, m)
        starts = worlds.starts.astype(np.int64)  # (B, 3) row, col, orientation
        self._states[:] = (starts[:, 2] * m + starts[:, 0]) * m + starts[:, 1]
        self._observe()
        self.step_count = 0
        return self.observation

    def step(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, dict]:
        """Apply (B,) actions. Returns (observation, done, info)."""
        if self.step_count >= self.config.episode_length:
            raise AnlError("the episode is over: call reset() first")
        actions = torch.as_tensor(actions).numpy()  # (B,)
        shifts = self._state_shifts[self._states // self._plane, actions]  # (B,)
        # The last observation is the depth ahead of each pose: at BLOCKED_AHEAD_DEPTH, FORWARD stays.
        shifts[(self._observed <= BLOCKED_AHEAD_DEPTH) & (actions == Action.FORWARD)] = 0
        self._states += shifts
        self._observe()
        self.step_count += 1
        done = torch.full((self.batch_size,), self.step_count == self.config.episode_length, dtype=torch.bool)
        return self.observation, done, {"step": self.step_count}

    def true_states(self) -> torch.Tensor:
        """(B, 3) int64 row, col, orientation of every true pose."""
        return torch.from_numpy(self._pose_of_state[self._states])

    def known_map(self, setting: Setting) -> PaperMap:
        """The map designs, all a Maze2D perception knows (there are no scenes to render)."""
        if setting != Setting.PAPER:
            raise AnlError(f"maze2d has no {setting} map: its perception knows the map designs only")
        return PaperMap(self.maps.clone(), ())

    def _observe(self) -> None:
        self._observed[:] = self._flat_depths[self._env_offsets + self._states]

    def _draw_mazes(self) -> MazeSet:
        m = self.config.size
        designs = np.stack([random_design(m, self.config.generator, rng) for rng in self._rngs])
        starts = np.stack([random_start(design, rng) for design, rng in zip(designs, self._rngs)])
        return MazeSet(designs, starts)
