"""`anl bench gym`: steps/s of the vectorised Gymnasium adapter against the plain batched env + updater loop.

Both run the same random actions on the same B Maze2D episodes, side by side:
each repeat times the plain loop, the adapter and the adapter without copies back
to back, so that the machine's load hits all three alike; only the steps are
timed (the resets draw the same mazes in all). The figure is the median over the
repeats of the adapter's rate over the same repeat's plain rate (1.0: no
overhead): a repeat lasts a fraction of a second, and a best-of-repeats taken on
each side apart lets one lucky plain repeat decide the ratio. The adapter's steps
also copy the observations out (or, with copy=False, hand out views:
"ratio_views") and compute the rewards, the info and the end's metrics.
"""
import time
from dataclasses import dataclass

import numpy as np
import torch

from anl_ti.conventions import NUM_ACTIONS
from anl_ti.envs.registry import env_spec
from anl_ti.errors import AnlError
from anl_ti.runtime import init_taichi

DEFAULT_BATCH = 256
TARGET_RATIO = 0.8  # the adapter's steps/s over the plain loop's, at B = 256 in 2D


@dataclass(frozen=True)
class GymBenchConfig:
    batch: int = DEFAULT_BATCH
    size: int = 7
    episode_length: int = 15
    episodes: int = 20  # batched episodes per repeat
    repeats: int = 9
    seed: int = 0

    def __post_init__(self):
        if self.batch < 1 or self.episodes < 1 or self.repeats < 1:
            raise AnlError("batch, episodes and repeats must be positive")


def _plain_seconds(spec, config: GymBenchConfig, actions: np.ndarray) -> float:
    env = spec.make_env(config.size, config.episode_length, config.batch)
    updater = spec.updater()
    steps = torch.from_numpy(actions)  # (L, B) int32
    seconds = 0.0
    for episode in range(config.episodes):
        observation = env.reset(seed=config.seed + episode)
        belief = updater.reset(env, observation)
        start = time.perf_counter()
        for step in range(config.episode_length):
            observation, _, _ = env.step(steps[step])
            belief = updater.step(belief, steps[step], observation, env)
        seconds += time.perf_counter() - start
    return seconds


def _adapter_seconds(config: GymBenchConfig, actions: np.ndarray, copy: bool) -> float:
    from anl_ti.gym import make_vector

    vector = make_vector("maze2d", config.batch, copy, size=config.size, episode_length=config.episode_length)
    seconds = 0.0
    for episode in range(config.episodes):
        vector.reset(seed=config.seed + episode)
        start = time.perf_counter()
        for step in range(config.episode_length):
            vector.step(actions[step])
        seconds += time.perf_counter() - start
    return seconds


def bench_gym(config: GymBenchConfig) -> dict:
    init_taichi()
    spec = env_spec("maze2d")
    actions = np.random.default_rng(config.seed).integers(
        NUM_ACTIONS, size=(config.episode_length, config.batch)).astype(np.int32)
    warm = GymBenchConfig(config.batch, config.size, config.episode_length, 1, 1, config.seed)
    _plain_seconds(spec, warm, actions)  # compile (or load) the kernels outside the timings
    _adapter_seconds(warm, actions, True)
    plain, adapter, views = [], [], []
    for _ in range(config.repeats):
        plain.append(_plain_seconds(spec, config, actions))
        adapter.append(_adapter_seconds(config, actions, True))
        views.append(_adapter_seconds(config, actions, False))
    plain, adapter, views = np.array(plain), np.array(adapter), np.array(views)
    steps = config.batch * config.episode_length * config.episodes
    return {
        "env": "maze2d", "batch": config.batch, "m": config.size, "l": config.episode_length,
        "repeats": config.repeats,
        "adapter_steps_per_second": float(np.median(steps / adapter)),
        "adapter_views_steps_per_second": float(np.median(steps / views)),
        "plain_steps_per_second": float(np.median(steps / plain)),
        "ratio": float(np.median(plain / adapter)), "ratio_views": float(np.median(plain / views)),
        "target_ratio": TARGET_RATIO,
    }
