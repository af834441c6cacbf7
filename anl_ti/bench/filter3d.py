"""Benchmark of the Maze3D filter: the fused step against a torch memory copy of the belief, side by side.

A second floor beside the copy: `kernels.filter3d.stream_product`, a Taichi kernel
that only multiplies the belief by the likelihood in one flat parallel loop (no
transition, no normalisation): the least any Taichi step costs on this machine.
"""
import time
from dataclasses import dataclass

import numpy as np
import torch

from anl_ti.conventions import NUM_ACTIONS, NUM_ORIENTATIONS, Action
from anl_ti.filters.filter3d import Filter3D
from anl_ti.maze import random_design
from anl_ti.runtime import init_taichi
from anl_ti.world.maze_world import WorldConfig, design_to_occupancy
from kernels.filter3d import stream_product

DEFAULT_BATCHES = (64, 256)
# The copy is short and easily disturbed by the other threads of the shared machine: its best of several rounds.
COPY_ROUNDS = 5


@dataclass(frozen=True)
class Filter3DBenchConfig:
    batches: tuple[int, ...] = DEFAULT_BATCHES
    repeats: int = 20
    seed: int = 0


def _worlds(batch: int, rng: np.random.Generator) -> torch.Tensor:
    """(B, G, G) uint8 occupancy of B Maze3D worlds (designs drawn as in Maze3D.reset)."""
    config = WorldConfig()
    designs = [random_design(config.design_size, config.generator, rng) for _ in range(batch)]
    return torch.from_numpy(np.stack([design_to_occupancy(d, config) for d in designs]))


def _seconds_per_call(call, repeats: int) -> float:
    """The fastest of `repeats` calls: the machine is shared, and the minimum is the least disturbed."""
    call()  # compile / warm the caches
    fastest = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        fastest = min(fastest, time.perf_counter() - start)
    return fastest


def _timing(batch: int, config: Filter3DBenchConfig, rng: np.random.Generator) -> dict:
    occupancy = _worlds(batch, rng)
    filt = Filter3D()
    start = time.perf_counter()
    filt.prepare(occupancy)
    prepare = time.perf_counter() - start
    shape = (batch, NUM_ORIENTATIONS, *occupancy.shape[1:])
    belief = torch.rand(shape) * filt.free
    belief /= belief.sum((1, 2, 3), keepdim=True)
    likelihood = torch.rand(shape) * filt.free + 0.5  # dense, as a learned likelihood is
    forward = torch.full((batch,), int(Action.FORWARD), dtype=torch.int32)
    mixed = torch.from_numpy(rng.integers(NUM_ACTIONS, size=batch).astype(np.int32))
    target = torch.empty_like(belief)
    copy = min(_seconds_per_call(lambda: target.copy_(belief), config.repeats) for _ in range(COPY_ROUNDS))
    stream = min(_seconds_per_call(lambda: stream_product(belief.view(-1), likelihood.view(-1), target.view(-1)),
                                   config.repeats) for _ in range(COPY_ROUNDS))
    forward_step = _seconds_per_call(lambda: filt.fused_step(belief, forward, likelihood), config.repeats)
    mixed_step = _seconds_per_call(lambda: filt.fused_step(belief, mixed, likelihood), config.repeats)
    return {
        "batch": batch,
        "prepare_seconds_per_world": prepare / batch,
        "forward_ms": forward_step * 1e3, "mixed_ms": mixed_step * 1e3, "copy_ms": copy * 1e3,
        "forward_ratio_to_copy": forward_step / copy, "mixed_ratio_to_copy": mixed_step / copy,
        "taichi_stream_ms": stream * 1e3, "taichi_stream_ratio_to_copy": stream / copy,
    }


def bench_filter3d(config: Filter3DBenchConfig) -> dict:
    """Per-step time of the fused 70 x 70 x 4 update (all FORWARD, and mixed actions) beside a copy of the belief."""
    init_taichi()
    rng = np.random.default_rng(config.seed)
    return {"threads": torch.get_num_threads(), "filter3d": [_timing(b, config, rng) for b in config.batches]}
