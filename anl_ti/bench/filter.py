"""Benchmarks: the batched filter against a reference run side by side."""
import time
from dataclasses import dataclass

import numpy as np
import torch

from anl_ti.bench.reference_filter import ReferenceFilter
from anl_ti.conventions import FREE, NUM_ACTIONS, NUM_ORIENTATIONS, WALL
from anl_ti.datasets import load_test_set
from anl_ti.envs.maze2d import Maze2D, Maze2DConfig
from anl_ti.envs.registry import env_spec
from anl_ti.evaluate import EvalConfig, evaluate
from anl_ti.filters.maze2d import FusedDepthFilter
from anl_ti.maze import MazeSet, eller_design
from anl_ti.methods.markov import MarkovLocalization
from anl_ti.paper import MAZE2D_SETTINGS
from anl_ti.runtime import init_taichi

BELIEF_BENCH_START = (1, 1, 0)  # row, col, orientation of every true pose (a free cell of any maze)
# Steps per CPU-second of the original release's Python filter on this machine
# class (issue #2), for the record beside our own side-by-side reference.
ORIGINAL_STEPS_PER_SECOND = {7: 15_000, 21: 8_000}


@dataclass(frozen=True)
class FilterBenchConfig:
    episodes: int = 1000
    reference_episodes: int = 20
    belief_batch: int = 256
    belief_grid: int = 70
    repeats: int = 20
    seed: int = 0


def _reference_steps_per_second(size: int, length: int, episodes: int, seed: int) -> float:
    mazes = load_test_set(size).subset(episodes)
    rng = np.random.default_rng(seed)
    start = time.perf_counter()
    for design, pose in zip(mazes.designs, mazes.starts):
        episode = ReferenceFilter(design, pose)
        for action in rng.integers(NUM_ACTIONS, size=length):
            episode.step(int(action))
    return episodes * length / (time.perf_counter() - start)


def _belief_update_timing(config: FilterBenchConfig) -> dict:
    """Seconds per belief cell of one fused belief update at B x 70 x 70 (the updater alone, on
    observations the environment made beforehand), of the environment's own step (motion and depth,
    the simulator's work, timed apart), and of a torch copy of the belief's bytes."""
    grid, batch = config.belief_grid, config.belief_batch
    rng = np.random.default_rng(config.seed)
    designs = np.full((batch, grid, grid), WALL, dtype=np.uint8)
    maze = grid - 1 if grid % 2 == 0 else grid  # the largest odd maze that fits
    for b in range(batch):
        designs[b, :maze, :maze] = eller_design(maze, rng)
    env = Maze2D(Maze2DConfig(size=grid, episode_length=config.repeats + 1), batch)
    starts = np.tile(np.array(BELIEF_BENCH_START), (batch, 1))
    updater = FusedDepthFilter()
    updater.reset(env, env.reset(worlds=MazeSet(designs, starts)))
    belief = torch.rand(updater.belief.shape) * (env.designs == FREE).unsqueeze(1)  # (B, O, H, W) every free state
    actions = torch.from_numpy(rng.integers(NUM_ACTIONS, size=(config.repeats, batch)).astype(np.int32))
    cells = batch * NUM_ORIENTATIONS * grid * grid

    observations = []
    start = time.perf_counter()
    for k in range(config.repeats):
        observations.append(env.step(actions[k])[0])
    env_step = (time.perf_counter() - start) / config.repeats
    # The updater reads the env's true poses only for its peaks; its motion and likelihood come from
    # the actions and observations, so replaying them after the env has stepped times the filter alone.
    belief = updater.step(belief, actions[0], observations[0], env)  # compile
    start = time.perf_counter()
    for k in range(1, config.repeats):
        belief = updater.step(belief, actions[k], observations[k], env)
    kernel = (time.perf_counter() - start) / (config.repeats - 1)
    source, target = belief, belief.clone()
    target.copy_(source)
    start = time.perf_counter()
    for _ in range(config.repeats):
        target.copy_(source)
    floor = (time.perf_counter() - start) / config.repeats
    return {
        "batch": batch, "grid": grid,
        "ns_per_cell": kernel / cells * 1e9, "copy_ns_per_cell": floor / cells * 1e9,
        "ratio_to_copy": kernel / floor, "env_step_ns_per_cell": env_step / cells * 1e9,
    }


def bench_filter(config: FilterBenchConfig) -> dict:
    init_taichi()
    settings = []
    spec = env_spec("maze2d")
    for size, length in MAZE2D_SETTINGS:
        mazes = load_test_set(size)
        result = evaluate(spec, MarkovLocalization(), mazes, EvalConfig(length, config.episodes, config.seed))
        reference = _reference_steps_per_second(size, length, config.reference_episodes, config.seed)
        settings.append({
            "m": size, "l": length, "steps_per_second": result.steps_per_second,
            "reference_steps_per_second": reference, "ratio_to_reference": result.steps_per_second / reference,
            "ratio_to_original": (
                result.steps_per_second / ORIGINAL_STEPS_PER_SECOND[size] if size in ORIGINAL_STEPS_PER_SECOND else None
            ),
        })
    return {"markov": settings, "belief_update": _belief_update_timing(config)}
