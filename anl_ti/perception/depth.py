"""Maze2D's perceptual model: the exact one-hot depth likelihood."""
import torch

from anl_ti.conventions import NUM_ORIENTATIONS
from anl_ti.perception.known_map import PaperMap, Setting
from kernels import filter2d


class DepthPerception:
    """Likelihood 1 at the states whose depth (the sensor model, from the map design) equals the observed
    one, else 0."""

    setting = Setting.PAPER  # the map design alone

    def __init__(self):
        self.depths: torch.Tensor | None = None  # (B, O, H, W) uint8 the depth every state would observe

    def begin(self, known: PaperMap) -> None:
        """The depth maps of the known map designs."""
        batch, height, width = known.maps.shape
        self.depths = torch.zeros(batch, NUM_ORIENTATIONS, height, width, dtype=torch.uint8)
        filter2d.depth_maps(known.maps.contiguous().view(-1), self.depths.view(-1), batch, height, width)

    def likelihood(self, observation: torch.Tensor, known: PaperMap) -> torch.Tensor:
        """(B,) int32 depths -> (B, 4, H, W) float32 one-hot likelihood (0 on walls, whose depth is 0)."""
        likelihood = torch.empty(self.depths.shape, dtype=torch.float32)  # (B, O, H, W)
        states = self.depths[0].numel()
        filter2d.depth_likelihood(self.depths.view(-1), observation, likelihood.view(-1), states)
        return likelihood
