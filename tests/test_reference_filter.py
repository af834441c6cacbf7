"""The benchmark's side-by-side reference does the same work as the kernels."""
import numpy as np
import torch

from anl_ti.bench.reference_filter import ReferenceFilter
from anl_ti.conventions import NUM_ACTIONS
from anl_ti.datasets import load_test_set
from anl_ti.envs.maze2d import Maze2D, Maze2DConfig
from anl_ti.filters.maze2d import FusedDepthFilter


def test_reference_filter_agrees_with_the_batched_environment():
    mazes = load_test_set(15).subset(10)
    length = 30
    env = Maze2D(Maze2DConfig(size=15, episode_length=length), batch_size=10)
    updater = FusedDepthFilter()
    belief = updater.reset(env, env.reset(worlds=mazes))
    episodes = [ReferenceFilter(d, s) for d, s in zip(mazes.designs, mazes.starts)]
    actions = np.random.default_rng(0).integers(NUM_ACTIONS, size=(length, 10))
    for step in range(length + 1):
        for b, episode in enumerate(episodes):
            np.testing.assert_allclose(belief[b].numpy(), episode.belief, rtol=1e-4, atol=1e-7)
            assert env.true_states()[b].tolist() == list(episode.pose)
        if step < length:
            observation, _, _ = env.step(torch.from_numpy(actions[step]))
            belief = updater.step(belief, torch.from_numpy(actions[step]), observation, env)
            for b, episode in enumerate(episodes):
                episode.step(int(actions[step, b]))
