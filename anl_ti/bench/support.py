"""Benchmark of the likelihood on the predicted belief's support against the whole likelihood, side by side.

Both runs evaluate the same Maze3D test episodes (the first episodes of the first few test
worlds) through `render-lcn` with the same method: one as the pipeline runs it, the
perception asked for the likelihood on the predicted belief's support only
(`anl_ti.pipeline.PerceptionFilter`, `belief_support`); the reference with the same
perception behind `WholeLikelihood`, which hides `likelihood_on`, so every step takes the
product with every view. Each run counts the seconds its likelihoods took; the ratio is the
reference's over the pruned run's. An episode's randomness depends only on (seed, episode), so
the two take the same actions as long as the beliefs agree, and reach the same accuracy.
"""
import time
from dataclasses import dataclass, replace

import torch

from anl_ti.bench.eval3d import bench_episodes, check_episode_choice
from anl_ti.envs.maze3d_spec import EPISODE_LENGTH, GRID_SIZE
from anl_ti.envs.registry import env_spec
from anl_ti.errors import AnlError
from anl_ti.evaluate import EvalConfig, evaluate
from anl_ti.methods.registry import MethodSpec, build_method
from anl_ti.pipeline import PerceptionFilter
from anl_ti.runtime import init_taichi
from anl_ti.world.test_worlds import EPISODES_PER_WORLD

PERCEPTION = "render-lcn"
METHODS = ("anl", "markov")  # anl: the shipped checkpoint of the landmark count


@dataclass(frozen=True)
class SupportBenchConfig:
    worlds: int = 2
    episodes_per_world: int = EPISODES_PER_WORLD  # as many as the test set has in a world
    landmarks: int = 10
    method: str = "anl"
    seed: int = 0


def check_config(config: SupportBenchConfig) -> None:
    if config.method not in METHODS:
        raise AnlError(f"unknown method '{config.method}' (choose from {', '.join(METHODS)})")
    check_episode_choice(config.worlds, config.episodes_per_world, config.landmarks)


class TimedLikelihood:
    """A perception whose likelihoods add their seconds to `timer["seconds"]`; no `likelihood_on`, so
    a PerceptionFilter asks it for the whole likelihood at every step."""

    def __init__(self, perception, timer: dict):
        self.perception = perception
        self.setting = perception.setting
        self.timer = timer

    def begin(self, known) -> None:
        self.perception.begin(known)

    def likelihood(self, observation, known) -> torch.Tensor:
        return self._timed(self.perception.likelihood, observation, known)

    def _timed(self, likelihood, *arguments) -> torch.Tensor:
        start = time.perf_counter()
        result = likelihood(*arguments)
        self.timer["seconds"] += time.perf_counter() - start
        return result


class TimedSupportLikelihood(TimedLikelihood):
    """The same, asked for the likelihood on the predicted belief's support (a SupportLikelihood)."""

    def likelihood_on(self, observation, known, support) -> torch.Tensor:
        return self._timed(self.perception.likelihood_on, observation, known, support)


def timed_spec(spec, wrapper, timer: dict):
    """`spec` whose updaters (a baseline's and a policy's without a CNN of its own) see through
    `wrapper(perception, timer)`."""
    def updater():
        return PerceptionFilter(wrapper(spec.make_perception(), timer), spec.make_filter())

    return replace(spec, make_updater=updater, make_trained_updater=lambda model: updater())


def _run(spec, method, episodes, config: SupportBenchConfig, wrapper) -> dict:
    timer = {"seconds": 0.0}
    eval_config = EvalConfig(episode_length=EPISODE_LENGTH, episodes=len(episodes), seed=config.seed)
    result = evaluate(timed_spec(spec, wrapper, timer), method, episodes, eval_config)
    return {
        "seconds": result.seconds, "likelihood_seconds": timer["seconds"], "acc": result.acc,
        "acc_within1": result.metrics["acc_within1"],
    }


def bench_support(config: SupportBenchConfig) -> dict:
    """Seconds of the likelihood on the support and of the whole likelihood, on the same episodes."""
    check_config(config)
    init_taichi()
    options = (("landmarks", config.landmarks), ("textures", "seen"), ("perception", PERCEPTION))
    spec = env_spec("maze3d", **dict(options))
    episodes = bench_episodes(spec.test_worlds(GRID_SIZE), config.worlds, config.episodes_per_world)
    checkpoint = str(spec.shipped_policy(GRID_SIZE, EPISODE_LENGTH)) if config.method == "anl" else None
    method = build_method(MethodSpec(config.method, GRID_SIZE, EPISODE_LENGTH, checkpoint, env="maze3d",
                                     env_options=options))
    started = time.perf_counter()
    support = _run(spec, method, episodes, config, TimedSupportLikelihood)
    whole = _run(spec, method, episodes, config, TimedLikelihood)
    return {
        "method": config.method, "perception": PERCEPTION, "landmarks": config.landmarks, "textures": "seen",
        "worlds": config.worlds, "episodes": len(episodes), "episode_length": EPISODE_LENGTH,
        "threads": torch.get_num_threads(), "support": support, "whole": whole,
        "likelihood_ratio": whole["likelihood_seconds"] / support["likelihood_seconds"],
        "ratio": whole["seconds"] / support["seconds"],
        "wall_seconds": time.perf_counter() - started,
    }
