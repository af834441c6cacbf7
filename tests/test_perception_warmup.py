"""The perception warm start: its loss, and a few rounds on a tiny world change the CNN."""
import math

import numpy as np
import pytest
import torch

from anl_ti.envs.maze3d import EpisodeSet, Maze3D, Maze3DConfig, random_start
from anl_ti.errors import AnlError
from anl_ti.models.perception3d import PerceptionCNN
from anl_ti.train.perception_warmup import WarmupConfig, likelihood_figures, likelihood_loss, warm_up
from anl_ti.world.maze_world import WorldConfig

TINY = Maze3DConfig(world=WorldConfig(grid_size=12, design_size=5, corridor_cells=3), landmarks=0, design_pool="random")


def test_loss_is_the_mean_negative_log_posterior_of_the_true_state():
    likelihood = torch.zeros(2, 4, 3, 3)
    likelihood[0, 1, 2, 0] = 3.0
    likelihood[0, 0, 0, 0] = 1.0
    likelihood[1, 3, 1, 1] = 2.0
    likelihood[1, 2, 1, 1] = 2.0
    true_states = torch.tensor([[2, 0, 1], [1, 1, 3]])
    expected = -(math.log(3 / 4) + math.log(1 / 2)) / 2
    assert math.isclose(float(likelihood_loss(likelihood, true_states)), expected, rel_tol=1e-6)
    figures = likelihood_figures(likelihood, true_states)
    assert figures["top1"] == 0.5  # the second ties, and its first maximum is orientation 2, not its true 3


@pytest.mark.slow
def test_a_few_rounds_step_the_cnn_and_report_each():
    env = Maze3D(TINY, 1)
    env.reset(seed=0)
    world = env.worlds[0]
    rng = np.random.default_rng(0)

    def draw(count):
        starts = np.array([[*p, o] for p, o in (random_start(world, TINY.agent_radius, rng) for _ in range(count))])
        return EpisodeSet((world,), np.arange(count), np.zeros(count, dtype=np.int64), starts, 0)

    torch.manual_seed(0)
    model = PerceptionCNN()
    before = {name: value.clone() for name, value in model.state_dict().items()}
    reports = []
    import anl_ti.train.perception_warmup as warmup

    with pytest.MonkeyPatch.context() as patch:
        # The tiny grid's env in place of the spec's 70 x 70 one.
        patch.setattr(warmup, "maze3d_env", lambda batch_size, size, landmarks=None: Maze3D(TINY, batch_size))
        result = warm_up(model, WarmupConfig(rounds=2, queries=4), draw, reports.append)
    assert result["rounds"] == 2 and [r["round"] for r in reports] == [1, 2]
    assert all(math.isfinite(r["loss"]) for r in reports)
    changed = [name for name, value in model.state_dict().items() if not torch.equal(value, before[name])]
    assert {"conv1.weight", "conv2.weight", "fc.weight", "log_sharpness"} <= set(changed)


def test_a_warm_start_needs_a_budget():
    with pytest.raises(AnlError, match="budget"):
        WarmupConfig()
