"""The Perception interface every perceptual model implements, and what they all read from an env.

A perceptual model turns B first-person frames into a likelihood over every state:
  begin(env)                  after each reset that brings new worlds: what is per world
                              (memory features, interpolation weights, rendered views);
  likelihood(frames, env)     frames (B, H, W, 3) uint8 -> (B, 4, H_grid, W_grid) float32,
                              >= 0, 0 on wall cells.
"""
from abc import ABC, abstractmethod

import numpy as np
import torch

from anl_ti.errors import AnlError

RGB = 3


def env_occupancy(env) -> np.ndarray:
    """(B, H, W) uint8 map of every environment, 1 = wall (the one place that knows where the env keeps it)."""
    return env.maps.numpy()


def unique_worlds(env) -> tuple[list[int], torch.Tensor]:
    """The environments that stand for the distinct worlds of the batch (one each, first
    occurrence; worlds are the same when they are the same object, as the B environments of
    an evaluation batch or of a training rollout share theirs), and the (B,) int64 index of
    each environment's world among them. What is per world is computed once per world."""
    first: dict[int, int] = {}  # id(world) -> its index among the distinct worlds
    representatives: list[int] = []
    world = torch.empty(env.batch_size, dtype=torch.int64)
    for b, item in enumerate(env.worlds):
        if id(item) not in first:
            first[id(item)] = len(representatives)
            representatives.append(b)
        world[b] = first[id(item)]
    return representatives, world


def check_frames(frames, env) -> torch.Tensor:
    """frames as a (B, H, W, 3) uint8 tensor of the env's camera, else a one-line AnlError."""
    camera = env.config.camera
    expected = (env.batch_size, camera.height, camera.width, RGB)
    if not isinstance(frames, torch.Tensor):
        frames = torch.as_tensor(np.asarray(frames))
    if tuple(frames.shape) != expected or frames.dtype != torch.uint8:
        raise AnlError(f"frames must be uint8 {expected}, got {frames.dtype} {tuple(frames.shape)}".replace("torch.", ""))
    return frames.contiguous()


class Perception(ABC):
    """A perceptual model behind the pipeline's interface (module docstring)."""

    name: str

    @abstractmethod
    def begin(self, env) -> None:
        """Compute what is per world for the env's current worlds."""

    @abstractmethod
    def likelihood(self, frames, env) -> torch.Tensor:
        """(B, 4, H, W) float32 >= 0, 0 on walls, for frames (B, h, w, 3) uint8."""

    def describe(self, frames: torch.Tensor) -> torch.Tensor:
        """(N, h, w, 3) uint8 frames -> (N, D) unit descriptions, compared by cosine similarity."""
        raise NotImplementedError(f"perception '{self.name}' has no frame description")

    def log_likelihood(self, cosine: torch.Tensor) -> torch.Tensor:
        """The log of the likelihood the model gives a state whose description has this cosine
        similarity with the frame's: k (cos - 1) for the map exp(k (cos - 1))."""
        return self.sharpness_value() * (cosine - 1.0)

    def sharpness_value(self) -> float:
        return float(self.sharpness)

    def _require_begun(self, ready: bool) -> None:
        if not ready:
            raise AnlError(f"perception '{self.name}': call begin(env) after reset before likelihood()")
