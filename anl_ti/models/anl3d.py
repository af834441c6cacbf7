"""The 3D Active Neural Localization model: the policy and the perceptual model it sees through.

With the `learned` perception, A3C updates one set of weights: the policy
(anl_ti/models/policy3d.py) and the perceptual CNN (anl_ti/models/perception3d.py)
whose likelihoods, through the belief update, are the policy's input; checkpoints
hold both under the prefixes `policy.` and `perception.` (architecture "anl3d").
With `scan` the model holds the depth-scan network (anl_ti/models/depth_scan.py) as its
perception, trained supervised before the policy and kept fixed by A3C (architecture
"anl3d-scan"), so that one file is all the agent needs. With a fixed perception (`render`: the views at every state of the known map;
`hog`) the model is the policy alone, `perception` is None, and the architecture
names the perception ("anl3d-render"), so that a checkpoint says what it sees through.
`forward` is the policy's, so the model is a `Policy` of the pipeline.
"""
import torch
from torch import nn

from anl_ti.models.depth_scan import DepthScanCNN
from anl_ti.models.perception3d import PerceptionCNN
from anl_ti.models.policy3d import Policy3D

ARCHITECTURE = "anl3d"  # the policy and the learned CNN
LEARNED = "learned"
SCAN = "scan"
# Perceptions whose weights the model holds, by name: the module of each.
PERCEPTION_MODULES = {LEARNED: PerceptionCNN, SCAN: DepthScanCNN}
FIXED_PERCEPTIONS = ("render", "render-lcn", "hog")  # perceptions without weights a policy can be trained through
PERCEPTION_PREFIX = "perception."


def architecture_for(perception: str) -> str:
    """The checkpoint architecture of an ANL3D model seeing through `perception`."""
    return ARCHITECTURE if perception == LEARNED else f"{ARCHITECTURE}-{perception}"


def perception_of(architecture: str) -> str | None:
    """The perception an ANL3D architecture sees through; None for another architecture."""
    for perception in (*PERCEPTION_MODULES, *FIXED_PERCEPTIONS):
        if architecture_for(perception) == architecture:
            return perception
    return None


class ANL3D(nn.Module):
    def __init__(self, grid_size: int, episode_length: int, perception: str = LEARNED):
        super().__init__()
        self.policy = Policy3D(grid_size, episode_length)
        module = PERCEPTION_MODULES.get(perception)
        self.perception = module() if module is not None else None

    @property
    def size(self) -> int:
        """The belief grid's side, as Policy2D's `size`."""
        return self.policy.grid_size

    def forward(
        self, belief: torch.Tensor, maps: torch.Tensor, history: torch.Tensor, observation, time_step: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        return self.policy(belief, maps, history, observation, time_step)


def perception_state(model_state: dict) -> dict:
    """The perceptual CNN's weights inside an ANL3D state dict."""
    return {key[len(PERCEPTION_PREFIX):]: value for key, value in model_state.items() if key.startswith(PERCEPTION_PREFIX)}
