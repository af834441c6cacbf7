"""The 3D policy: the paper's layer sizes, what its input sees, and its gradients."""
import torch
import torch.nn.functional as F

from anl_ti.pipeline import start_history
from anl_ti.models.policy3d import HEAD_INPUT, Policy3D, convolved_size


def inputs(batch, grid, length, generator):
    belief = torch.rand(batch, 4, grid, grid, generator=generator)
    belief /= belief.sum(dim=(1, 2, 3), keepdim=True)
    design = (torch.rand(batch, grid, grid, generator=generator) > 0.7).to(torch.uint8)
    time_step = torch.randint(1, length + 1, (batch,), generator=generator)
    return belief, design, start_history(batch), None, time_step


def test_layer_sizes_are_the_papers():
    policy = Policy3D(70, 30)
    assert convolved_size(70) == 20  # (70 - 7) // 3 + 1 = 22, then 3x3: 20
    assert policy.conv1.weight.shape == (16, 5, 7, 7) and policy.conv1.stride == (3, 3)
    assert policy.conv2.weight.shape == (16, 16, 3, 3)
    assert policy.projection.weight.shape == (256, 16 * 20 * 20)
    assert HEAD_INPUT == 256 + 5 * 8 + 8
    logits, value = policy(*inputs(3, 70, 30, torch.Generator().manual_seed(0)))
    assert logits.shape == (3, 3) and value.shape == (3, 1)


def test_forward_equals_a_plain_nchw_forward_on_the_max_normalised_belief():
    torch.manual_seed(0)
    policy = Policy3D(16, 8)
    belief, design, history, observation, time_step = inputs(4, 16, 8, torch.Generator().manual_seed(1))
    shape = belief / belief.flatten(1).max(dim=1).values[:, None, None, None]
    x = torch.cat([shape, design.unsqueeze(1).float()], dim=1)
    x = F.elu(policy.conv2(F.elu(policy.conv1(x))))
    features = torch.cat([policy.projection(x.flatten(1)), policy.action_embedding(history).flatten(1),
                          policy.time_embedding(time_step)], dim=1)
    logits, value = policy(belief, design, history, observation, time_step)
    assert torch.allclose(logits, policy.actor(features), atol=1e-5)
    assert torch.allclose(value, policy.critic(features), atol=1e-5)


def test_the_belief_scale_does_not_matter_but_its_shape_does():
    policy = Policy3D(16, 8)
    belief, design, history, observation, time_step = inputs(2, 16, 8, torch.Generator().manual_seed(2))
    logits, _ = policy(belief, design, history, observation, time_step)
    scaled, _ = policy(belief * 1e-3, design, history, observation, time_step)
    assert torch.allclose(logits, scaled, atol=1e-5)
    moved, _ = policy(belief.roll(3, dims=3), design, history, observation, time_step)
    assert not torch.allclose(logits, moved, atol=1e-4)


def test_gradients_reach_every_parameter_and_the_belief():
    policy = Policy3D(16, 8).double()
    belief, design, history, observation, time_step = inputs(2, 16, 8, torch.Generator().manual_seed(3))
    belief = belief.double().requires_grad_()
    logits, value = policy(belief, design, history, observation, time_step)
    (logits.sum() + value.sum()).backward()
    assert belief.grad is not None and belief.grad.abs().sum() > 0
    for name, parameter in policy.named_parameters():
        assert parameter.grad is not None, name
