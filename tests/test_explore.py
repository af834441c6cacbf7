"""The scripted explore-then-turn strategy: its actions on hand-made beliefs, and as the 3D imitation teacher."""
import numpy as np
import pytest
import torch
from click.testing import CliRunner

from anl_ti.conventions import Action, Orientation
from anl_ti.envs.registry import env_spec
from anl_ti.methods.explore import ExploreConfig, explore_actions
from anl_ti.models.anl3d import ANL3D
from anl_ti.train.imitation import ImitationConfig, Imitator
from anl_ti.train.teachers import ExploreTeacher
from cli import main

SIZE = 10
LENGTH = 30
CONFIG = ExploreConfig()
FIRST_FORWARD = CONFIG.cycle_turns  # the first step of a cycle that may move


def _corridor_beliefs() -> tuple[torch.Tensor, torch.Tensor]:
    """Two agents in a walled 10 x 10 room believed at (5, 2) facing east: the first with the room open ahead,
    the second with a wall `look_ahead` cells ahead of it; a faint second hypothesis each, facing north."""
    maps = torch.zeros(2, SIZE, SIZE, dtype=torch.uint8)
    maps[:, 0, :] = maps[:, -1, :] = maps[:, :, 0] = maps[:, :, -1] = 1
    maps[1, 5, 2 + CONFIG.look_ahead] = 1
    belief = torch.zeros(2, 4, SIZE, SIZE)
    belief[:, Orientation.EAST, 5, 2] = 0.7
    belief[:, Orientation.NORTH, 1, 1] = 0.3
    return belief, maps


def test_it_turns_first_moves_where_the_map_is_open_and_turns_at_the_end():
    belief, maps = _corridor_beliefs()
    turn, forward = int(Action.TURN_LEFT), int(Action.FORWARD)
    for step in range(LENGTH):
        actions = explore_actions(belief, maps, step, LENGTH, CONFIG).tolist()
        moving = step % (CONFIG.cycle_turns + CONFIG.cycle_forwards) >= FIRST_FORWARD
        exploring = step < LENGTH - CONFIG.final_turns
        expected_open = forward if moving and exploring else turn
        assert actions == [expected_open, turn], step  # the second agent's way is walled ahead


def test_it_reads_the_most_likely_state():
    belief, maps = _corridor_beliefs()
    belief[0, Orientation.NORTH, CONFIG.look_ahead, 2] = 0.9  # the north hypothesis leads, the wall at row 0 ahead
    actions = explore_actions(belief, maps, FIRST_FORWARD, LENGTH, CONFIG)
    assert actions[0] == Action.TURN_LEFT
    belief[0, Orientation.NORTH, CONFIG.look_ahead, 2] = 0.0
    belief[0, Orientation.NORTH, CONFIG.look_ahead + 1, 2] = 0.9  # now row 1 is the cell ahead: open
    assert explore_actions(belief, maps, FIRST_FORWARD, LENGTH, CONFIG)[0] == Action.FORWARD


def test_the_teacher_labels_its_one_action():
    belief, maps = _corridor_beliefs()

    class Env:
        batch_size, step_count = 2, FIRST_FORWARD

        class config:
            episode_length = LENGTH

    Env.maps = maps
    labels = ExploreTeacher().labels(Env, belief)
    assert labels.planned.tolist() == [Action.FORWARD, Action.TURN_LEFT]
    assert labels.optimal.sum(axis=1).tolist() == [1, 1] and np.array_equal(labels.optimal, labels.safe)
    assert labels.optimal[np.arange(2), labels.planned].all()


@pytest.mark.slow
@pytest.mark.parametrize("perception, teacher", [("render", "explore"), ("scan", "aml-slow")])
def test_a_3d_imitation_round_rolls_out_keeps_no_frames_and_updates_the_policy(perception, teacher):
    torch.manual_seed(0)
    length, envs = 8, 2
    spec = env_spec("maze3d", landmarks=5, perception=perception)
    policy = ANL3D(70, length, perception=perception)
    before = {name: value.clone() for name, value in policy.state_dict().items()}
    config = ImitationConfig(rollout_envs=envs, minibatch=8, updates_per_round=2)
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-3)
    training = spec.training_worlds(70, 0, 0, np.random.default_rng(0))
    imitator = Imitator(spec, policy, policy, optimizer, training, config, length, gamma=0.99, value_weight=0.5,
                        seed=0, teacher=teacher)
    steps, accurate = imitator.round()
    assert steps == envs * length and 0 <= accurate <= envs
    dataset = imitator.dataset
    assert dataset.count == envs * length and not dataset.keeps_observation
    assert torch.equal(dataset.optimal.sum(dim=1)[:dataset.count], torch.ones(dataset.count, dtype=torch.long))
    inputs, *_ = dataset.sample(4, torch.Generator().manual_seed(0))
    assert inputs.observation is None
    changed = [name for name, value in policy.state_dict().items() if not torch.equal(value, before[name])]
    assert "policy.actor.weight" in changed


def test_teachers_are_checked_against_the_env():
    runner = CliRunner()
    for args in (["train", "maze2d", "--teacher", "explore", "--steps", "10"],
                 ["train", "maze2d", "--teacher", "aml-slow", "--steps", "10"],
                 ["train", "maze3d", "--teacher", "explore", "--perception", "learned", "--steps", "10"]):
        result = runner.invoke(main, args)
        assert result.exit_code == 2 and result.output.startswith("anl: error:"), (args, result.output)
        assert result.output.count("\n") == 1 and "teacher" in result.output
