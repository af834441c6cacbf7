"""The Perception interface every perceptual model implements, and what they all read from a known map.

A perceptual model declares its `setting` (anl_ti/perception/known_map.py) and receives the known
map of that setting (a `PaperMap` or a `KnownWorld`), never the environment; it turns B
first-person frames into a likelihood over every state:
  begin(known)                after each reset that brings new worlds: what is per world
                              (memory features, interpolation weights, rendered views);
  likelihood(frames, known)   frames (B, H, W, 3) uint8 -> (B, 4, H_grid, W_grid) float32,
                              >= 0, 0 on wall cells.
"""
from abc import ABC, abstractmethod

import numpy as np
import torch

from anl_ti.errors import AnlError
from anl_ti.perception.known_map import PaperMap, Setting, distinct_worlds

RGB = 3


def env_occupancy(known: PaperMap) -> np.ndarray:
    """(B, H, W) uint8 map of every environment, 1 = wall."""
    return known.maps.numpy()


def unique_worlds(known: PaperMap) -> tuple[list[int], torch.Tensor]:
    """The environments that stand for the distinct worlds of the batch (one each, first
    occurrence; worlds are the same when they have the same key, as the B environments of
    an evaluation batch or of a training rollout share theirs), and the (B,) int64 index of
    each environment's world among them. What is per world is computed once per world."""
    return distinct_worlds(known.worlds)


def check_frames(frames, known: PaperMap) -> torch.Tensor:
    """frames as a (B, H, W, 3) uint8 tensor of the map's camera, else a one-line AnlError."""
    camera = known.camera
    expected = (known.batch_size, camera.height, camera.width, RGB)
    if not isinstance(frames, torch.Tensor):
        frames = torch.as_tensor(np.asarray(frames))
    if tuple(frames.shape) != expected or frames.dtype != torch.uint8:
        raise AnlError(f"frames must be uint8 {expected}, got {frames.dtype} {tuple(frames.shape)}".replace("torch.", ""))
    return frames.contiguous()


class Perception(ABC):
    """A perceptual model behind the pipeline's interface (module docstring)."""

    name: str
    setting: Setting  # the known map it receives: a PaperMap (paper) or a KnownWorld (known-world)

    @abstractmethod
    def begin(self, known: PaperMap) -> None:
        """Compute what is per world for the known map's current worlds."""

    @abstractmethod
    def likelihood(self, frames, known: PaperMap) -> torch.Tensor:
        """(B, 4, H, W) float32 >= 0, 0 on walls, for frames (B, h, w, 3) uint8."""

    def describe(self, frames: torch.Tensor) -> torch.Tensor:
        """(N, h, w, 3) uint8 frames -> (N, D) unit descriptions, compared by cosine similarity."""
        raise AnlError(f"perception '{self.name}' has no frame description to plan on (AML needs one: "
                       "--perception hog|learned|render|render-lcn)")

    def log_likelihood(self, cosine: torch.Tensor) -> torch.Tensor:
        """The log of the likelihood the model gives a state whose description has this cosine
        similarity with the frame's: k (cos - 1) for the map exp(k (cos - 1))."""
        return self.sharpness_value() * (cosine - 1.0)

    def sharpness_value(self) -> float:
        return float(self.sharpness)

    def _require_begun(self, ready: bool) -> None:
        if not ready:
            raise AnlError(f"perception '{self.name}': call begin(known) after reset before likelihood()")
