"""The 2D policy, its checkpoints (ours and the original layout), and the A3C loss."""
import json

import pytest
import torch
import torch.nn.functional as F
from click.testing import CliRunner

from anl_ti.errors import AnlError
from anl_ti.envs.registry import env_spec
from anl_ti.models.checkpoint import POLICY_KEYS, load_policy, save_checkpoint
from anl_ti.models.policy2d import HEAD_INPUT, Policy2D, elu
from anl_ti.pipeline import NO_ACTION, push_history, start_history
from anl_ti.train.a3c import TrainConfig, actor_critic_loss
from anl_ti.train.shared_adam import new_adam_state, shared_adam

MAZE2D = env_spec("maze2d")
from cli import main


def original_layout_state_dict(size, length):
    """A synthetic state dict with the original release's names and shapes."""
    shapes = {
        "policy_conv1.weight": (16, 5, 3, 3), "policy_conv1.bias": (16,),
        "policy_conv2.weight": (16, 16, 3, 3), "policy_conv2.bias": (16,),
        "proj_layer.weight": (256, 16 * (size - 4) ** 2), "proj_layer.bias": (256,),
        "action_emb_layer.weight": (4, 8), "depth_emb_layer.weight": (size, 8), "time_emb_layer.weight": (length + 1, 8),
        "critic_linear.weight": (1, 312), "critic_linear.bias": (1,),
        "actor_linear.weight": (3, 312), "actor_linear.bias": (3,),
    }
    generator = torch.Generator().manual_seed(0)
    return {name: torch.randn(shape, generator=generator) * 0.1 for name, shape in shapes.items()}


def test_elu_equals_torch_elu_and_its_gradient_checks():
    x = torch.linspace(-6, 6, 97, dtype=torch.float64).reshape(97, 1) * torch.rand(1, 5, dtype=torch.float64)
    assert torch.allclose(elu(x), F.elu(x), rtol=0, atol=1e-12)
    assert torch.autograd.gradcheck(elu, (x.clone().requires_grad_(),))


def test_policy_matches_a_plain_nchw_forward_with_torch_elu():
    """The channels-last convolutions and the ELU rewrite leave the policy's function unchanged."""
    torch.manual_seed(0)
    size, length, batch = 7, 15, 6
    policy = Policy2D(size, length)
    belief = torch.rand(batch, 4, size, size)
    design = (torch.rand(batch, size, size) > 0.5).to(torch.uint8)
    history, depth, time_step = start_history(batch), torch.randint(0, size, (batch,)), torch.randint(1, length + 1, (batch,))
    x = torch.cat([belief, design.unsqueeze(1).float()], dim=1)
    x = F.elu(policy.policy_conv2(F.elu(policy.policy_conv1(x))))
    features = torch.cat([
        policy.proj_layer(x.flatten(1)), policy.action_emb_layer(history).flatten(1),
        policy.depth_emb_layer(depth), policy.time_emb_layer(time_step),
    ], dim=1)
    logits, value = policy(belief, design, history, depth, time_step)
    assert torch.allclose(logits, policy.actor_linear(features), atol=1e-5)
    assert torch.allclose(value, policy.critic_linear(features), atol=1e-5)


@pytest.mark.parametrize("size,length", [(7, 15), (15, 20), (21, 60)])
def test_policy_shapes_match_the_original_layout(size, length):
    policy = Policy2D(size, length)
    assert HEAD_INPUT == 312
    state = original_layout_state_dict(size, length)
    assert set(policy.state_dict()) == set(state) == set(POLICY_KEYS)
    policy.load_state_dict(state)
    batch = 3
    logits, value = policy(
        torch.rand(batch, 4, size, size), torch.zeros(batch, size, size, dtype=torch.uint8),
        start_history(batch), torch.ones(batch, dtype=torch.long), torch.full((batch,), length, dtype=torch.long),
    )
    assert logits.shape == (batch, 3) and value.shape == (batch, 1)


def test_history_keeps_the_last_five_actions_oldest_first():
    history = start_history(2)
    assert torch.all(history == NO_ACTION)
    for action in (0, 1, 2, 2, 1, 0):
        history = push_history(history, torch.tensor([action, 2 - action]))
    assert history[0].tolist() == [1, 2, 2, 1, 0] and history[1].tolist() == [1, 0, 0, 1, 2]


def test_original_state_dict_evaluates_through_the_cli(tmp_path):
    path = tmp_path / "original.pt"
    torch.save(original_layout_state_dict(7, 15), path)
    result = CliRunner().invoke(main, ["eval", "maze2d", "-m", "7", "-l", "15", "--method", "anl", "--checkpoint", str(path), "-n", "20", "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["method"] == "anl"
    wrong_setting = CliRunner().invoke(main, ["eval", "maze2d", "-m", "7", "-l", "30", "--method", "anl", "--checkpoint", str(path)])
    assert wrong_setting.exit_code == 2 and "l=15" in wrong_setting.stderr


def test_truncated_and_foreign_checkpoints_give_one_line_errors(tmp_path):
    good = tmp_path / "good.pt"
    save_checkpoint(good, {"env": "maze2d", "architecture": "policy2d", "size": 7, "episode_length": 15,
                           "model": Policy2D(7, 15).state_dict()})
    load_policy(good, MAZE2D, 7, 15)
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good.read_bytes()[:1000])
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    text = tmp_path / "text.pt"
    text.write_text("hello")
    for path in (truncated, foreign, text, tmp_path / "missing.pt"):
        with pytest.raises(AnlError):
            load_policy(path, MAZE2D, 7, 15)
        result = CliRunner().invoke(main, ["eval", "maze2d", "--method", "anl", "--checkpoint", str(path), "-n", "5"])
        assert result.exit_code == 2 and result.stderr.count("\n") == 1 and str(path) in result.stderr


def test_actor_critic_loss_matches_a_hand_computation():
    config = TrainConfig(size=7, episode_length=2, output="unused.pt", gamma=0.5, gae_lambda=1.0, entropy_weight=0.1, value_weight=0.5)
    log_probs = torch.tensor([[-1.0], [-2.0]], requires_grad=True)
    entropies = torch.tensor([[0.3], [0.2]])
    values = torch.tensor([[0.4], [0.6]], requires_grad=True)
    rewards = torch.tensor([[1.0], [2.0]])
    bootstrap = torch.tensor([0.8])
    loss = actor_critic_loss(log_probs, entropies, values, rewards, bootstrap, config)
    # returns: R1 = 2 + 0.5*0.8 = 2.4, R0 = 1 + 0.5*2.4 = 2.2
    value_loss = 0.5 * (2.4 - 0.6) ** 2 + 0.5 * (2.2 - 0.4) ** 2
    # GAE with lambda 1: A1 = 2 + 0.4 - 0.6 = 1.8, A0 = (1 + 0.3 - 0.4) + 0.5 * 1.8 = 1.8
    policy_loss = -(-2.0 * 1.8) - 0.1 * 0.2 - (-1.0 * 1.8) - 0.1 * 0.3
    assert loss.item() == pytest.approx(policy_loss + 0.5 * value_loss, rel=1e-6)


def test_shared_adam_state_is_one_state_for_every_optimizer():
    model = Policy2D(7, 15)
    state = new_adam_state(model)
    config = TrainConfig(size=7, episode_length=15, output="unused.pt")
    first, second = shared_adam(model, state, config), shared_adam(model, state, config)
    for optimizer in (first, second):
        for parameter in model.parameters():
            parameter.grad = torch.ones_like(parameter)
        optimizer.step()
    assert all(entry["step"].item() == 2 for entry in state)
    assert all(entry["exp_avg"].is_shared() for entry in state)
