"""How well one view localizes: the rank of the true state in a perceptual model's likelihood.

On one random Maze3D world, frames at `poses` uniformly random poses (each a continuous
position in a free cell and an orientation) are scored by a perceptual model; for each,
the true state's rank (1 + the number of states with a larger likelihood, out of the
4 x free cells), whether it is the argmax, and the mean log of the true state's
normalised likelihood (the log posterior after one view from a uniform prior: the
calibration figure that the fixed sharpness k of `hog` and `render` is chosen by).
Times: `begin` once, `likelihood` per frame (B = 1, median of the frames).
"""
import time
from dataclasses import dataclass

import numpy as np
import torch

from anl_ti.envs.maze3d import Maze3D, Maze3DConfig, random_start
from anl_ti.perception.registry import build_perception
from anl_ti.world.views import render_poses


@dataclass(frozen=True)
class PerceptionProbe:
    name: str
    states: int
    median_rank: float
    argmax_share: float
    within_ten_share: float
    mean_log_posterior: float
    begin_seconds: float
    seconds_per_frame: float


def probe_perception(name: str, poses: int = 1000, landmarks: int = 5, seed: int = 0, **options) -> PerceptionProbe:
    env = Maze3D(Maze3DConfig(landmarks=landmarks), 1)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    samples = [random_start(env.worlds[0], env.config.agent_radius, rng) for _ in range(poses)]
    positions = np.array([position for position, _ in samples])
    orientations = np.array([orientation for _, orientation in samples])
    frames = torch.from_numpy(env.renderer.render(render_poses(positions, orientations), env.scenes,
                                                  world_index=np.zeros(poses, dtype=np.int32)))
    height, width = env.scenes.occupancy.shape[1:]
    cells = np.floor(positions).astype(np.int64)
    true_state = (orientations * height + cells[:, 0]) * width + cells[:, 1]  # flat o * H * W + row * W + col

    perception = build_perception(name, **options)
    start = time.perf_counter()
    known = env.known_map(perception.setting)
    perception.begin(known)
    begin_seconds = time.perf_counter() - start
    ranks, hits, log_posteriors, seconds = [], [], [], []
    for k in range(poses):
        start = time.perf_counter()
        likelihood = perception.likelihood(frames[k : k + 1], known).flatten()  # (4 H W,)
        seconds.append(time.perf_counter() - start)
        true_value = likelihood[true_state[k]]
        ranks.append(1 + int((likelihood > true_value).sum()))
        hits.append(int(likelihood.argmax()) == true_state[k])
        log_posteriors.append(float(torch.log(true_value / likelihood.sum())))
    ranks = np.array(ranks)
    return PerceptionProbe(
        name=name,
        states=int((env.scenes.occupancy[0] == 0).sum()) * 4,
        median_rank=float(np.median(ranks)),
        argmax_share=float(np.mean(hits)),
        within_ten_share=float(np.mean(ranks <= 10)),
        mean_log_posterior=float(np.mean(log_posteriors)),
        begin_seconds=begin_seconds,
        seconds_per_frame=float(np.median(seconds)),
    )
