"""A Maze2D policy that reads the hypotheses: `--arch hypotheses2d`.

The original layout (anl_ti/models/policy2d.py) sees the belief as an image and
mostly learns from its last actions, depth and time; where two to four
hypotheses are left it barely reads where they differ. This one looks at each
hypothesis the way the agent would if it were true:

- the `HYPOTHESES` poses of most mass, each with the map patch around it
  rotated into its frame (row 0 of the patch is straight ahead, the centre
  column is the agent's), `PATCH_RADIUS` cells each way;
- one small network (two layers on the flattened patch, shared weights)
  encodes every patch, with the hypothesis' share of the mass beside it; a
  CNN there measured 3x slower for the evaluation's batch of 1000;
- the set is pooled twice: the mass-weighted mean (what the hypotheses agree
  on) and the mass-weighted mean absolute deviation from it (where they
  differ, which is what the next actions should test), so that the policy is
  invariant to the order of the hypotheses;
- with the last actions, the depth and the time embedded as in the original,
  one hidden layer, then actor and critic.
"""
import torch
from torch import nn

from anl_ti.conventions import NUM_ACTIONS, NUM_ORIENTATIONS, ORIENTATION_STEP, WALL
from anl_ti.models.policy2d import EMBEDDING, elu
from anl_ti.pipeline import HISTORY

ARCHITECTURE = "hypotheses2d"
HYPOTHESES = 8  # the poses of most mass the policy reads
PATCH_RADIUS = 4  # cells each way: a 9 x 9 egocentric patch
HYPOTHESIS_FEATURES = 64
HIDDEN = 256


def egocentric_offsets(radius: int) -> torch.Tensor:
    """(4, P, P, 2) the (d_row, d_col) on the map of every patch cell, per orientation: patch row i is
    radius - i steps ahead, patch column j is j - radius steps to the right."""
    side = 2 * radius + 1
    ahead = radius - torch.arange(side).view(side, 1).expand(side, side)  # (P, P)
    right = torch.arange(side).view(1, side).expand(side, side) - radius
    offsets = []
    for orientation in range(NUM_ORIENTATIONS):
        forward = torch.tensor(ORIENTATION_STEP[orientation])
        to_right = torch.tensor(ORIENTATION_STEP[(orientation - 1) % NUM_ORIENTATIONS])  # a right turn's heading
        offsets.append(ahead[..., None] * forward + right[..., None] * to_right)
    return torch.stack(offsets)


def padded_offsets(width: int, radius: int) -> torch.Tensor:
    """(4, P * P) int64: each patch cell's flat offset from the pose's cell in the map padded by `radius`."""
    offsets = egocentric_offsets(radius)
    return (offsets[..., 0] * (width + 2 * radius) + offsets[..., 1]).flatten(1)


def hypothesis_patches(design: torch.Tensor, states: torch.Tensor, radius: int,
                       offsets: torch.Tensor | None = None) -> torch.Tensor:
    """(B, H, W) designs, (B, K) flat states o * H * W + row * W + col -> (B, K, P * P) float egocentric
    patches, row-major, walls 1; cells beyond the map are walls. `offsets`: `padded_offsets(W, radius)`."""
    _, height, width = design.shape
    if offsets is None:
        offsets = padded_offsets(width, radius)
    padded = nn.functional.pad(design.float(), (radius, radius, radius, radius), value=float(WALL))
    cell = states % (height * width)
    centre = (cell // width + radius) * (width + 2 * radius) + cell % width + radius  # (B, K) in the padded map
    flat = centre.unsqueeze(2) + offsets[states // (height * width)]  # (B, K, P P)
    return padded.flatten(1).gather(1, flat.flatten(1)).view(flat.shape)


class HypothesisPolicy2D(nn.Module):
    """Actor-critic over the hypotheses of most mass, each seen in its own frame."""

    def __init__(self, size: int, episode_length: int):
        super().__init__()
        self.size = size
        self.episode_length = episode_length
        self.register_buffer("patch_offsets", padded_offsets(size, PATCH_RADIUS), persistent=False)
        patch_cells = (2 * PATCH_RADIUS + 1) ** 2
        self.patch_layer1 = nn.Linear(patch_cells + 1, HYPOTHESIS_FEATURES)  # the patch and its mass
        self.patch_layer2 = nn.Linear(HYPOTHESIS_FEATURES, HYPOTHESIS_FEATURES)
        self.action_embedding = nn.Embedding(NUM_ACTIONS + 1, EMBEDDING)  # the actions and NO_ACTION
        self.depth_embedding = nn.Embedding(size, EMBEDDING)
        self.time_embedding = nn.Embedding(episode_length + 1, EMBEDDING)
        head_input = 2 * HYPOTHESIS_FEATURES + 1 + (HISTORY + 2) * EMBEDDING  # pooled sets, their count, embeddings
        self.hidden = nn.Linear(head_input, HIDDEN)
        self.actor = nn.Linear(HIDDEN, NUM_ACTIONS)
        self.critic = nn.Linear(HIDDEN, 1)

    def encode_hypotheses(self, patches: torch.Tensor, mass: torch.Tensor) -> torch.Tensor:
        """(B, K, P P) patches and (B, K) normalised mass -> (B, K, F) features, one network for all."""
        x = elu(self.patch_layer1(torch.cat([patches, mass.unsqueeze(2)], dim=2)))
        return elu(self.patch_layer2(x))

    def forward(
        self,
        belief: torch.Tensor,  # (B, 4, H, W)
        design: torch.Tensor,  # (B, H, W), 1 = wall
        history: torch.Tensor,  # (B, 5) long, oldest first, NO_ACTION pads
        depth: torch.Tensor,  # (B,) int, the current observation
        time_step: torch.Tensor,  # (B,) long, 1..L: the number of the action to choose
    ) -> tuple[torch.Tensor, torch.Tensor]:
        mass, states = belief.flatten(1).topk(min(HYPOTHESES, belief[0].numel()), dim=1)  # (B, K)
        patches = hypothesis_patches(design, states, PATCH_RADIUS, self.patch_offsets)  # (B, K, P P)
        return self.act_on(patches, mass, history, depth, time_step)

    def act_on(self, patches: torch.Tensor, mass: torch.Tensor, history: torch.Tensor, depth: torch.Tensor,
               time_step: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The policy on K hypotheses given as (B, K, P P) patches and their (B, K) mass, in any order."""
        weights = mass / mass.sum(dim=1, keepdim=True).clamp(min=torch.finfo(mass.dtype).tiny)  # (B, K)
        features = self.encode_hypotheses(patches, weights)  # (B, K, F)
        mean = (weights[..., None] * features).sum(dim=1)  # (B, F)
        spread = (weights[..., None] * (features - mean[:, None]).abs()).sum(dim=1)  # (B, F)
        hypotheses = (mass > 0).sum(dim=1, keepdim=True).to(mass.dtype) / mass.shape[1]  # (B, 1)
        x = torch.cat([
            mean, spread, hypotheses,
            self.action_embedding(history).flatten(1),  # (B, 40)
            self.depth_embedding(depth.long()),  # (B, 8)
            self.time_embedding(time_step),  # (B, 8)
        ], dim=1)
        x = elu(self.hidden(x))
        return self.actor(x), self.critic(x)  # (B, 3), (B, 1)
