"""Benchmark of the Maze3D evaluation: B environments at once against one at a time, side by side.

Both runs go through `anl_ti.evaluate.evaluate` on the same test episodes (the first
episodes of the first few test worlds, as the 1000-episode test set has 50 in each
world): batched, every episode in one batch of B environments, so each world's memory
images (or, with `render`, its views at every state) are computed once per batch and
every step is one launch for all B; the reference loop, batch size 1, each episode alone
(its world's perception prepared again, one environment per step). Both compile on one
warm-up episode first, outside the timing. An episode's randomness depends only on (seed,
episode), so the two runs take the same actions and should reach the same accuracy.
The default (2 worlds, 3 episodes each) runs in under a minute on 2 cores; the batched
run's advantage grows with the episodes per world (the test set has 50).
"""
import time
from dataclasses import dataclass

import numpy as np
import torch

from anl_ti.envs.maze3d import EpisodeSet
from anl_ti.envs.maze3d_spec import EPISODE_LENGTH, GRID_SIZE
from anl_ti.envs.registry import env_spec
from anl_ti.errors import AnlError
from anl_ti.evaluate import EvalConfig, evaluate
from anl_ti.methods.registry import MethodSpec, build_method
from anl_ti.models.anl3d import LEARNED
from anl_ti.runtime import init_taichi
from anl_ti.table3d import WARM_START
from anl_ti.world.maze_world import LANDMARK_COUNTS
from anl_ti.world.test_worlds import EPISODES_PER_WORLD, TEST_EPISODES

DEFAULT_PERCEPTIONS = ("hog", "render")
# scan: the shipped depth network (the paper's setting); render-lcn: the known world's reference, side by side;
# learned: the CNN of the committed warm start.
BENCH_PERCEPTIONS = ("scan", *DEFAULT_PERCEPTIONS, "render-lcn", LEARNED)
REFERENCE_BATCH = 1
TEST_WORLDS = TEST_EPISODES // EPISODES_PER_WORLD


@dataclass(frozen=True)
class Eval3DBenchConfig:
    perceptions: tuple[str, ...] = DEFAULT_PERCEPTIONS
    worlds: int = 2  # test worlds the episodes run in
    episodes_per_world: int = 3
    landmarks: int = 10
    method: str = "markov"
    seed: int = 0


def check_config(config: Eval3DBenchConfig) -> None:
    if not config.perceptions:
        raise AnlError("no perceptions given")
    unknown = [name for name in config.perceptions if name not in BENCH_PERCEPTIONS]
    if unknown:
        raise AnlError(f"unknown perception '{unknown[0]}' (choose from {', '.join(BENCH_PERCEPTIONS)})")
    check_episode_choice(config.worlds, config.episodes_per_world, config.landmarks)


def check_episode_choice(worlds: int, episodes_per_world: int, landmarks: int) -> None:
    """A one-line error unless the first `episodes_per_world` episodes of the first `worlds` test
    worlds of K = `landmarks` exist."""
    if not 1 <= worlds <= TEST_WORLDS:
        raise AnlError(f"worlds must be between 1 and {TEST_WORLDS} (the test worlds), got {worlds}")
    if not 1 <= episodes_per_world <= EPISODES_PER_WORLD:
        raise AnlError(f"episodes per world must be between 1 and {EPISODES_PER_WORLD}, got {episodes_per_world}")
    if landmarks not in LANDMARK_COUNTS:
        raise AnlError(f"landmarks must be one of {', '.join(map(str, LANDMARK_COUNTS))}, got {landmarks}")


def bench_episodes(test_set: EpisodeSet, worlds: int, per_world: int) -> EpisodeSet:
    """The first `per_world` test episodes of each of the first `worlds` test worlds, world by world."""
    chosen = np.concatenate([np.flatnonzero(test_set.world_index == world)[:per_world] for world in range(worlds)])
    return test_set[chosen]


def _run(spec, method, episodes: EpisodeSet, config: Eval3DBenchConfig, batch: int) -> dict:
    eval_config = EvalConfig(episode_length=EPISODE_LENGTH, episodes=len(episodes), seed=config.seed,
                             batch_size=batch)
    result = evaluate(spec, method, episodes, eval_config)
    return {
        "batch": batch, "seconds": result.seconds, "episodes_per_second": result.episodes / result.seconds,
        "steps_per_second": result.steps_per_second, "acc": result.acc, "acc_within1": result.metrics["acc_within1"],
    }


def _timing(perception: str, config: Eval3DBenchConfig) -> dict:
    options = (("landmarks", config.landmarks), ("textures", "seen"), ("perception", perception))
    if perception == LEARNED:
        options += (("perception_checkpoint", str(WARM_START)),)
    spec = env_spec("maze3d", **dict(options))
    episodes = bench_episodes(spec.test_worlds(GRID_SIZE), config.worlds, config.episodes_per_world)
    method = build_method(MethodSpec(config.method, GRID_SIZE, EPISODE_LENGTH, env="maze3d",
                                     env_options=options))
    batched = _run(spec, method, episodes, config, len(episodes))
    loop = _run(spec, method, episodes, config, REFERENCE_BATCH)
    return {
        "perception": perception, "batched": batched, "loop": loop,
        "ratio": batched["episodes_per_second"] / loop["episodes_per_second"],
        "same_acc": (batched["acc"], batched["acc_within1"]) == (loop["acc"], loop["acc_within1"]),
    }


def bench_eval3d(config: Eval3DBenchConfig) -> dict:
    """Episodes/s of the batched Maze3D evaluation and of the one-at-a-time loop, per perception."""
    check_config(config)
    init_taichi()
    started = time.perf_counter()
    rows = [_timing(perception, config) for perception in config.perceptions]
    return {
        "method": config.method, "landmarks": config.landmarks, "textures": "seen", "worlds": config.worlds,
        "episodes": config.worlds * config.episodes_per_world, "episode_length": EPISODE_LENGTH,
        "threads": torch.get_num_threads(), "eval3d": rows, "wall_seconds": time.perf_counter() - started,
    }
