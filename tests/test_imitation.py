"""DAgger on the exact planner: the dataset, the learning, and the CLI's --teacher."""
import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from click.testing import CliRunner

from anl_ti.datasets import HeldOut, TrainingMazes
from anl_ti.envs.maze2d import Maze2D, Maze2DConfig
from anl_ti.envs.registry import env_spec
from anl_ti.filters.maze2d import FusedDepthFilter
from anl_ti.methods.optimal_batch import BatchOptimalPlanner, teacher_labels
from anl_ti.models.policy2d import Policy2D
from anl_ti.pipeline import PolicyInputs, start_history
from anl_ti.train.imitation import ImitationConfig, ImitationDataset, Imitator, set_cross_entropy
from cli import main

ROUNDS = 12
ROLLOUT_ENVS = 32


def test_dataset_is_a_ring_buffer():
    dataset = ImitationDataset(capacity=5, size=7)
    for start in (0, 3, 6):
        count = 3
        optimal = F.one_hot(torch.arange(start, start + count) % 3, 3).bool()
        returns = torch.arange(start, start + count, dtype=torch.float32)
        inputs = PolicyInputs(torch.rand(count, 4, 7, 7), torch.zeros(count, 7, 7, dtype=torch.uint8), start_history(count),
                              torch.ones(count, dtype=torch.long), torch.ones(count, dtype=torch.long))
        dataset.add(inputs, optimal, optimal | optimal.roll(1, 1), returns)
    assert dataset.count == 5
    assert sorted(dataset.returns.tolist()) == [4.0, 5.0, 6.0, 7.0, 8.0]  # the oldest four were overwritten
    kept = dataset.returns.long() % 3  # each sample's optimal action, from its number
    assert torch.equal(dataset.optimal.long().argmax(dim=1), kept)
    assert torch.equal(dataset.safe.sum(dim=1), torch.full((5,), 2)) and bool((dataset.safe >= dataset.optimal).all())


def test_set_cross_entropy_is_minus_the_log_of_the_set_s_probability():
    logits = torch.randn(6, 3, dtype=torch.float64, requires_grad=True)
    one_hot = F.one_hot(torch.tensor([0, 1, 2, 2, 1, 0]), 3).bool()
    assert torch.allclose(set_cross_entropy(logits, one_hot), F.cross_entropy(logits, one_hot.long().argmax(dim=1)))
    targets = torch.tensor([[1, 1, 0], [0, 1, 1], [1, 1, 1], [0, 0, 1], [1, 0, 1], [1, 0, 0]], dtype=torch.bool)
    expected = -(torch.softmax(logits, dim=1) * targets).sum(dim=1).log().mean()
    assert torch.allclose(set_cross_entropy(logits, targets), expected)
    assert set_cross_entropy(logits, torch.ones(6, 3, dtype=torch.bool)).abs() < 1e-12  # every action optimal: no loss
    assert torch.autograd.gradcheck(lambda x: set_cross_entropy(x, targets), (logits,))


def _agreement(policy, mazes, length):
    """The share of first actions that are optimal."""
    env = Maze2D(Maze2DConfig(7, length), len(mazes))
    observation = env.reset(worlds=mazes)
    belief = FusedDepthFilter().reset(env, observation)
    optimal = teacher_labels(env.designs.numpy(), belief.numpy(), np.full(len(mazes), length), BatchOptimalPlanner(100)).optimal
    with torch.no_grad():
        logits, _ = policy(belief, env.designs, start_history(len(mazes)), observation.long(), torch.ones(len(mazes), dtype=torch.long))
    return float(optimal[np.arange(len(mazes)), logits.argmax(dim=1).numpy()].mean())


@pytest.mark.slow
def test_imitation_learns_the_planner_s_first_action():
    torch.manual_seed(0)
    length = 6
    rng = np.random.default_rng(0)
    training = TrainingMazes(7, 100, HeldOut(frozenset(), frozenset()), rng)
    held_out = TrainingMazes(7, 50, HeldOut(frozenset(), frozenset()), np.random.default_rng(1)).draw(200)
    policy = Policy2D(7, length)
    before = _agreement(policy, held_out, length)
    config = ImitationConfig(rollout_envs=ROLLOUT_ENVS, minibatch=64, updates_per_round=16, dataset_capacity=5_000)
    optimizer = torch.optim.Adam(policy.parameters(), lr=config.learning_rate)
    imitator = Imitator(env_spec("maze2d"), policy, policy, optimizer, training, config, length, gamma=0.99, value_weight=0.5,
                        seed=0)
    for _ in range(ROUNDS):
        steps, accurate = imitator.round()
        assert steps == ROLLOUT_ENVS * length and 0 <= accurate <= ROLLOUT_ENVS
    after = _agreement(policy, held_out, length)
    assert after > before + 0.25


@pytest.mark.slow
def test_train_with_the_teacher_logs_both_phases(tmp_path):
    path = tmp_path / "taught.pt"
    args = ["train", "maze2d", "-m", "7", "-l", "5", "-j", "1", "--envs", "8", "--validation", "20", "--eval-every", "1",
            "--teacher", "optimal", "--teacher-minutes", "0.05", "--steps", "200", "-o", str(path), "--json"]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["steps"] >= 200
    phases = {row["phase"] for row in csv.DictReader(Path(path).with_suffix(".csv").open())}
    assert "imitation" in phases
    assert torch.load(path, weights_only=True)["latest"]["imitated"] is True
