"""The 2D policy of Active Neural Localization (paper, Appendix B).

Its parameter names and shapes are those of the original release, so that a
state dict saved there loads here with `load_state_dict` (docs/architecture.md, "File formats"):
policy_conv1 (16, 5, 3, 3), policy_conv2 (16, 16, 3, 3), proj_layer
(256, 16 (m-4)^2), action_emb_layer (4, 8), depth_emb_layer (m, 8),
time_emb_layer (L+1, 8), critic_linear (1, 312), actor_linear (3, 312).
"""
import torch
from torch import nn

from anl_ti.conventions import NUM_ACTIONS, NUM_ORIENTATIONS
from anl_ti.pipeline import HISTORY

ARCHITECTURE = "policy2d"  # its name in checkpoints
CONV_CHANNELS = 16
CONV_KERNEL = 3
PROJECTION = 256
EMBEDDING = 8
INPUT_CHANNELS = NUM_ORIENTATIONS + 1  # the belief planes and the map design
HEAD_INPUT = PROJECTION + HISTORY * EMBEDDING + EMBEDDING + EMBEDDING


class Policy2D(nn.Module):
    """Actor-critic over (belief, map, last actions, depth, time step)."""

    def __init__(self, size: int, episode_length: int):
        super().__init__()
        self.size = size
        self.episode_length = episode_length
        convolved = size - 2 * (CONV_KERNEL - 1)
        self.policy_conv1 = nn.Conv2d(INPUT_CHANNELS, CONV_CHANNELS, CONV_KERNEL)
        self.policy_conv2 = nn.Conv2d(CONV_CHANNELS, CONV_CHANNELS, CONV_KERNEL)
        self.proj_layer = nn.Linear(CONV_CHANNELS * convolved * convolved, PROJECTION)
        self.action_emb_layer = nn.Embedding(NUM_ACTIONS + 1, EMBEDDING)  # the actions and NO_ACTION
        self.depth_emb_layer = nn.Embedding(size, EMBEDDING)
        self.time_emb_layer = nn.Embedding(episode_length + 1, EMBEDDING)
        self.critic_linear = nn.Linear(HEAD_INPUT, 1)
        self.actor_linear = nn.Linear(HEAD_INPUT, NUM_ACTIONS)

    def forward(
        self,
        belief: torch.Tensor,  # (B, 4, H, W)
        design: torch.Tensor,  # (B, H, W), 1 = wall
        history: torch.Tensor,  # (B, 5) long, oldest first, NO_ACTION pads
        depth: torch.Tensor,  # (B,) int, the current observation
        time_step: torch.Tensor,  # (B,) long, 1..L: the number of the action to choose
    ) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([belief, design.unsqueeze(1).to(belief.dtype)], dim=1)  # (B, 5, H, W)
        # oneDNN's convolutions are several times faster on channels-last tensors; the second
        # one's output goes back to (C, H, W) order, which the projection of the original layout reads.
        x = x.contiguous(memory_format=torch.channels_last)
        x = elu(self.policy_conv1(x))
        x = elu(self.policy_conv2(x).contiguous())  # (B, 16, m-4, m-4)
        projection = self.proj_layer(x.flatten(1))  # (B, 256)
        features = torch.cat(
            [
                projection,
                self.action_emb_layer(history).flatten(1),  # (B, 40)
                self.depth_emb_layer(depth.long()),  # (B, 8)
                self.time_emb_layer(time_step),  # (B, 8)
            ],
            dim=1,
        )  # (B, 312)
        return self.actor_linear(features), self.critic_linear(features)  # (B, 3), (B, 1)


class _ELU(torch.autograd.Function):
    """F.elu (alpha 1) from the vectorised exp: ATen's CPU ELU evaluates expm1 one element at a time,
    which made its forward and backward a fifth of a 21 x 21 training step. elu(x) = max(x, exp(min(x, 0)) - 1), and its
    derivative is exp(min(x, 0)), kept from the forward pass so the backward is one product."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        slope = torch.clamp(x, max=0).exp_()  # the derivative
        ctx.save_for_backward(slope)
        return torch.maximum(x, slope - 1)

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        (slope,) = ctx.saved_tensors
        return grad * slope


def elu(x: torch.Tensor) -> torch.Tensor:
    """The policy's activation: F.elu's values and gradient."""
    return _ELU.apply(x)
