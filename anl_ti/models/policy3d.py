"""The 3D policy of Active Neural Localization (paper, Appendix B): Maze3D and the office.

The belief (4, H, W) stacked with the map design (1, H, W); conv 16 7x7
stride 3, conv 16 3x3 stride 1 (ELU after each), a projection to 256; the last
5 actions and the time step, each embedded in 8 dimensions, concatenated; an
actor (3 logits) and a critic (1 value) head.

The belief enters divided by its own maximum: over the ~13,600 states of a
70 x 70 maze a belief's values are ~1e-4, so small that the convolutions would
see the map alone until their weights had grown by orders of magnitude.
Divided by its maximum it keeps its shape, where the mass is, in [0, 1].
"""
import torch
from torch import nn
from torch.nn import functional

from anl_ti.conventions import NUM_ACTIONS, NUM_ORIENTATIONS
from anl_ti.models.policy2d import EMBEDDING, PROJECTION, elu
from anl_ti.pipeline import HISTORY

CONV_CHANNELS = 16
FIRST_KERNEL, FIRST_STRIDE = 7, 3
SECOND_KERNEL = 3
INPUT_CHANNELS = NUM_ORIENTATIONS + 1  # the belief planes and the map design
HEAD_INPUT = PROJECTION + HISTORY * EMBEDDING + EMBEDDING
ARCHITECTURE = "policy3d"


def convolved_size(grid_size: int) -> int:
    """Side of the second convolution's output on a grid_size x grid_size input."""
    return (grid_size - FIRST_KERNEL) // FIRST_STRIDE + 1 - (SECOND_KERNEL - 1)


class Policy3D(nn.Module):
    """Actor-critic over (belief, map, last actions, time step)."""

    def __init__(self, grid_size: int, episode_length: int):
        super().__init__()
        self.grid_size = grid_size
        self.episode_length = episode_length
        side = convolved_size(grid_size)
        self.conv1 = nn.Conv2d(INPUT_CHANNELS, CONV_CHANNELS, FIRST_KERNEL, stride=FIRST_STRIDE)
        self.conv2 = nn.Conv2d(CONV_CHANNELS, CONV_CHANNELS, SECOND_KERNEL)
        self.projection = nn.Linear(CONV_CHANNELS * side * side, PROJECTION)
        self.action_embedding = nn.Embedding(NUM_ACTIONS + 1, EMBEDDING)  # index NUM_ACTIONS pads the history
        self.time_embedding = nn.Embedding(episode_length + 1, EMBEDDING)
        self.actor = nn.Linear(HEAD_INPUT, NUM_ACTIONS)
        self.critic = nn.Linear(HEAD_INPUT, 1)

    def forward(
        self,
        belief: torch.Tensor,  # (B, 4, H, W)
        design: torch.Tensor,  # (B, H, W), 1 = wall
        history: torch.Tensor,  # (B, 5) long, oldest first, NO_ACTION pads
        observation: torch.Tensor | None,  # not read: the frame reaches the 3D policy through the belief
        time_step: torch.Tensor,  # (B,) long, 1..L: the number of the action to choose
    ) -> tuple[torch.Tensor, torch.Tensor]:
        peak = belief.flatten(1).amax(dim=1).clamp(min=torch.finfo(belief.dtype).tiny)  # (B,)
        # conv1 of (belief / peak, design) stacked, as two convolutions (it is linear): the belief's
        # part is divided by the peak after it, on the 16 x s x s output, and no (B, 5, H, W) copy is made.
        weight = self.conv1.weight  # (16, 5, k, k)
        x = (functional.conv2d(belief, weight[:, :NUM_ORIENTATIONS], None, FIRST_STRIDE) / peak[:, None, None, None]
             + functional.conv2d(design.unsqueeze(1).to(belief.dtype), weight[:, NUM_ORIENTATIONS:], self.conv1.bias,
                                 FIRST_STRIDE))
        x = elu(x)
        x = elu(self.conv2(x))  # (B, 16, s, s)
        features = torch.cat(
            [self.projection(x.flatten(1)), self.action_embedding(history).flatten(1), self.time_embedding(time_step)],
            dim=1,
        )  # (B, 304)
        return self.actor(features), self.critic(features)  # (B, 3), (B, 1)
