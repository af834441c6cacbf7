"""Maze2D's perceptual model: the exact one-hot depth likelihood."""
import torch

from anl_ti.pipeline import Environment
from kernels import filter2d


class DepthPerception:
    """Likelihood 1 at the states whose depth (`env.depths`, the sensor model) equals the observed one, else 0."""

    def begin(self, env: Environment) -> None:
        """Nothing to prepare: the environment's reset computed the depth maps of its mazes."""

    def likelihood(self, observation: torch.Tensor, env: Environment) -> torch.Tensor:
        """(B,) int32 depths -> (B, 4, H, W) float32 one-hot likelihood (0 on walls, whose depth is 0)."""
        likelihood = torch.empty(env.depths.shape, dtype=torch.float32)  # (B, O, H, W)
        states = env.depths[0].numel()
        filter2d.depth_likelihood(env.depths.view(-1), observation, likelihood.view(-1), states)
        return likelihood
