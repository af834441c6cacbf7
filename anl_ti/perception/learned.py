"""`learned`: the trainable CNN of anl_ti/models/perception3d.py against the memory images.

begin(known) encodes every memory image once per world; likelihood(frames, known) encodes the
B frames, takes the cosine with the memory features of the same world, maps it to
exp(k (cos - 1)) with the model's learned k, and interpolates to every state. Both paths
are differentiable: with autograd on, a loss on the likelihood reaches the CNN through the
frames and through the memory images. The memory features keep their graph from
begin(); a trainer that backpropagates more than once per begin() passes
retain_graph=True or calls begin() again.
"""
import torch

from anl_ti.models.perception3d import PerceptionCNN
from anl_ti.perception.base import Perception, check_frames
from anl_ti.perception.known_map import PaperMap, Setting
from anl_ti.perception.memory import MemoryGrid, unit

# Memory images encoded per forward pass: bounds the activations held at once without autograd.
ENCODE_CHUNK = 2048


class LearnedPerception(Perception):
    name = "learned"
    setting = Setting.PAPER  # the memory images alone

    def __init__(self, model: PerceptionCNN | None = None):
        self.model = model if model is not None else PerceptionCNN()
        self.memory: MemoryGrid | None = None

    def encode(self, images: torch.Tensor) -> torch.Tensor:
        """(M, 60, 108, 3) uint8 -> (M, 512) features, in chunks."""
        if not len(images):
            return torch.zeros(0, self.model.fc.out_features)
        return torch.cat([self.model(chunk) for chunk in images.split(ENCODE_CHUNK)])

    def begin(self, known: PaperMap) -> None:
        self.memory = MemoryGrid(known, self.encode)

    def likelihood(self, frames, known: PaperMap) -> torch.Tensor:
        self._require_begun(self.memory is not None)
        frames = check_frames(frames, known)
        return self.memory.likelihood(self.model(frames), self.model.sharpness)

    def describe(self, frames: torch.Tensor) -> torch.Tensor:
        return unit(self.encode(frames))

    def sharpness_value(self) -> float:
        return float(self.model.sharpness.detach())
