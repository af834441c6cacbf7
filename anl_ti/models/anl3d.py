"""The 3D Active Neural Localization model: the policy and the perceptual CNN, trained together.

A3C updates one set of weights: the policy (anl_ti/models/policy3d.py) and the
perceptual model (anl_ti/models/perception3d.py) whose likelihoods, through the
belief update, are the policy's input. `forward` is the policy's, so the model
is a `Policy` of the pipeline; `perception` is what a learned perception reads
(`anl_ti.perception.learned.LearnedPerception(model.perception)`). Checkpoints
hold both under the prefixes `policy.` and `perception.`.
"""
import torch
from torch import nn

from anl_ti.models.perception3d import PerceptionCNN
from anl_ti.models.policy3d import Policy3D

ARCHITECTURE = "anl3d"
PERCEPTION_PREFIX = "perception."


class ANL3D(nn.Module):
    def __init__(self, grid_size: int, episode_length: int):
        super().__init__()
        self.policy = Policy3D(grid_size, episode_length)
        self.perception = PerceptionCNN()

    def forward(
        self, belief: torch.Tensor, maps: torch.Tensor, history: torch.Tensor, observation, time_step: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        return self.policy(belief, maps, history, observation, time_step)


def perception_state(model_state: dict) -> dict:
    """The perceptual CNN's weights inside an ANL3D state dict."""
    return {key[len(PERCEPTION_PREFIX):]: value for key, value in model_state.items() if key.startswith(PERCEPTION_PREFIX)}
