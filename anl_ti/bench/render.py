"""`anl bench render`: frames per second of the Taichi ray caster and the NumPy reference, side by side.

Both render the same random poses in the same random Maze3D worlds (10
landmarks) in one process; each figure is the best of several timed runs, so
that other work on the machine shows as little as possible. The office row renders
random poses in the office (lights on: its ceiling panels, point lights every pixel
adds up) at the largest batch size, beside Maze3D's at the same batch size.
"""
import time
from dataclasses import dataclass

import numpy as np

from anl_ti.envs.maze3d import random_start
from anl_ti.errors import AnlError
from anl_ti.render.reference import render_reference
from anl_ti.runtime import init_taichi, ti
from anl_ti.world.maze_world import WorldConfig, random_world, stack_worlds
from anl_ti.world.office import office_world
from anl_ti.world.textures import make_texture_bank
from anl_ti.world.views import QUARTER_TURN, shared_ray_caster
from kernels.raycast import CameraConfig

DEFAULT_BATCHES = (1, 64, 1024)
TEXTURE_SEED = 0


@dataclass(frozen=True)
class RenderBenchConfig:
    batches: tuple[int, ...] = DEFAULT_BATCHES
    worlds: int = 16  # frames are spread over this many worlds
    landmarks: int = 10
    min_seconds: float = 1.0  # time spent per batch size and renderer, at least
    runs: int = 5  # the figure is the best run
    reference_frames: int = 64  # the reference renders at most this many frames per call
    agent_radius: float = 0.25
    seed: int = 0
    office: bool = True  # an office row, at the largest batch size


def _random_poses(worlds, count: int, config: RenderBenchConfig, rng) -> tuple[np.ndarray, np.ndarray]:
    world_index = rng.integers(len(worlds), size=count).astype(np.int32)
    poses = np.zeros((count, 3))
    for k, w in enumerate(world_index):
        position, orientation = random_start(worlds[w], config.agent_radius, rng)
        poses[k] = (*position, orientation * QUARTER_TURN)
    return poses, world_index


def _best_rate(render, frames: int, config: RenderBenchConfig) -> float:
    """Frames per second of the fastest of `runs` runs, each repeating `render` for a share of min_seconds."""
    render()  # compile and warm up
    start = time.perf_counter()
    render()
    repeats = max(1, int(config.min_seconds / config.runs / max(time.perf_counter() - start, 1e-9)))
    best = np.inf
    for _ in range(config.runs):
        start = time.perf_counter()
        for _ in range(repeats):
            render()
        best = min(best, (time.perf_counter() - start) / repeats)
    return frames / best


def bench_render(config: RenderBenchConfig) -> dict:
    if not config.batches or min(config.batches) < 1:
        raise AnlError("batch sizes must be positive")
    init_taichi()
    rng = np.random.default_rng(config.seed)
    bank = make_texture_bank(TEXTURE_SEED)
    worlds = [random_world(WorldConfig(), bank, config.landmarks, "seen", rng) for _ in range(config.worlds)]
    scenes = stack_worlds(worlds)
    camera = CameraConfig()
    caster = shared_ray_caster(TEXTURE_SEED, camera)
    rows = []
    for batch in config.batches:
        poses, world_index = _random_poses(worlds, batch, config, rng)
        out = np.empty((batch, camera.height, camera.width, 3), dtype=np.uint8)
        taichi_rate = _best_rate(lambda: caster.render(poses, scenes, world_index, out), batch, config)
        # The reference's memory grows with the batch: time it on a slice, per frame.
        reference_count = min(batch, config.reference_frames)
        reference_rate = _best_rate(
            lambda: render_reference(bank.images, camera, poses[:reference_count], scenes,
                                     world_index[:reference_count]),
            reference_count, config,
        )
        rows.append({
            "batch": batch,
            "taichi_frames_per_second": taichi_rate,
            "reference_frames_per_second": reference_rate,
            "ratio": taichi_rate / reference_rate,
        })
    result = {
        "threads": ti.lang.impl.current_cfg().cpu_max_num_threads,
        "frame": [camera.height, camera.width, 3],
        "render": rows,
    }
    if config.office:
        result["office"] = _office_row(caster, scenes, worlds, camera, config, rng)
    return result


def _office_row(caster, maze_scenes, maze_worlds, camera: CameraConfig, config: RenderBenchConfig, rng) -> dict:
    """Frames/s in the office (lights on) and in the Maze3D worlds at the same batch size, side by side."""
    batch = max(config.batches)
    office = office_world()
    office_poses, office_index = _random_poses([office], batch, config, rng)
    maze_poses, maze_index = _random_poses(maze_worlds, batch, config, rng)
    out = np.empty((batch, camera.height, camera.width, 3), dtype=np.uint8)
    office_scenes = stack_worlds([office])
    office_rate = _best_rate(lambda: caster.render(office_poses, office_scenes, office_index, out), batch, config)
    maze_rate = _best_rate(lambda: caster.render(maze_poses, maze_scenes, maze_index, out), batch, config)
    return {
        "batch": batch,
        "lights": len(office.lighting.lights),
        "office_frames_per_second": office_rate,
        "maze3d_frames_per_second": maze_rate,
        "ratio_to_maze3d": office_rate / maze_rate,
    }
