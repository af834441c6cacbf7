"""Evaluation of a localization method over a maze set (DESIGN, Metrics)."""
import time
from dataclasses import asdict, dataclass
from typing import Callable

import numpy as np
import torch

from anl_ti.datasets import load_test_set
from anl_ti.envs.maze2d import Maze2D, Maze2DConfig
from anl_ti.errors import AnlError
from anl_ti.maze import MazeSet, load_maze_set
from anl_ti.methods.registry import MethodSpec, build_method
from anl_ti.runtime import init_taichi

DEFAULT_BATCH = 1000


@dataclass(frozen=True)
class EvalConfig:
    episode_length: int
    episodes: int = 1000
    seed: int = 0
    batch_size: int = DEFAULT_BATCH


@dataclass(frozen=True)
class EvalResult:
    episodes: int
    acc: float  # final belief certain and on the true pose
    acc_argmax: float  # final argmax on the true pose
    mean_steps: float  # mean first step with a certain belief, over the accurate episodes
    seconds: float
    steps_per_second: float  # environment steps (episodes x L) per wall-clock second

    def as_dict(self) -> dict:
        return asdict(self)


def _run_batch(method, env: Maze2D, mazes: MazeSet, episode_ids: np.ndarray, seed: int, progress):
    """One batch of episodes; returns the final info and each episode's first certain step (-1: never)."""
    observation, belief, info = env.reset(mazes=mazes)
    method.begin(env, episode_ids, seed)
    certain_at = torch.where(info["certain"], 0, -1)  # (B,)
    for _ in range(env.config.episode_length):
        actions = method.act(env, observation, belief, info)
        observation, belief, _, _, info = env.step(actions)
        certain_at = torch.where((certain_at < 0) & info["certain"], env.step_count, certain_at)
        if progress is not None:
            progress(env.batch_size)
    return info, certain_at


def evaluate_maze2d(
    method,
    mazes: MazeSet,
    config: EvalConfig,
    progress: Callable[[int], None] | None = None,
) -> EvalResult:
    """Run `method` on the first `config.episodes` (design, start) pairs of `mazes`.

    Episodes are batched; episode k's randomness depends only on (seed, k),
    so results do not depend on the batch size. `progress` receives the number
    of environment steps done since its last call.
    """
    if not 1 <= config.episodes <= len(mazes):
        raise AnlError(f"episodes must be between 1 and {len(mazes)} (the maze set's size), got {config.episodes}")
    length = config.episode_length
    accurate = np.zeros(config.episodes, dtype=bool)
    argmax_correct = np.zeros(config.episodes, dtype=bool)
    first_certain = np.full(config.episodes, -1)
    env_config = Maze2DConfig(size=mazes.size, episode_length=length)
    # Compile (or load) the kernels on one episode so that the timing is of the work.
    _run_batch(method, Maze2D(env_config, 1), mazes.subset(1), np.zeros(1, dtype=np.int64), config.seed, None)
    start = time.perf_counter()
    for begin in range(0, config.episodes, config.batch_size):
        end = min(begin + config.batch_size, config.episodes)
        batch = MazeSet(mazes.designs[begin:end], mazes.starts[begin:end])
        episode_ids = np.arange(begin, end)
        info, certain_at = _run_batch(method, Maze2D(env_config, end - begin), batch, episode_ids, config.seed, progress)
        accurate[begin:end] = info["accurate"].numpy()
        argmax_correct[begin:end] = info["argmax_correct"].numpy()
        first_certain[begin:end] = certain_at.numpy()
    seconds = time.perf_counter() - start
    mean_steps = float(first_certain[accurate].mean()) if accurate.any() else float("nan")
    return EvalResult(
        episodes=config.episodes,
        acc=float(accurate.mean()),
        acc_argmax=float(argmax_correct.mean()),
        mean_steps=mean_steps,
        seconds=seconds,
        steps_per_second=config.episodes * length / seconds,
    )


@dataclass(frozen=True)
class Maze2DEvalRequest:
    """Everything `anl eval maze2d` asks for."""

    size: int
    episode_length: int
    method: str
    mazes_file: str | None = None
    episodes: int = 1000
    seed: int = 0
    checkpoint: str | None = None
    # Generalised AML's parameters (--method aml; see MethodSpec).
    lookahead: int | None = None
    greedy: int | None = None
    max_states: int | None = None
    ties: str | None = None


def run_maze2d_eval(request: Maze2DEvalRequest, progress: Callable[[int], None] | None = None) -> dict:
    """Build the method, load the maze set, evaluate; the result as a flat dict."""
    init_taichi()
    if request.mazes_file is None:
        mazes = load_test_set(request.size)
    else:
        mazes = load_maze_set(request.mazes_file, expected_size=request.size)
    method = build_method(MethodSpec(
        request.method, request.size, request.episode_length, request.checkpoint,
        request.lookahead, request.greedy, request.max_states, request.ties,
    ))
    config = EvalConfig(episode_length=request.episode_length, episodes=request.episodes, seed=request.seed)
    result = evaluate_maze2d(method, mazes, config, progress)
    # A method may add figures of its own (e.g. the planner's ceiling).
    extra = method.summary() if hasattr(method, "summary") else {}
    return {
        "env": "maze2d",
        "m": request.size,
        "l": request.episode_length,
        "method": request.method,
        **result.as_dict(),
        **extra,
    }
