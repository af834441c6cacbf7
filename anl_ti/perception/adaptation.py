"""Adapting the depth-scan network to one world on its memory images.

The network reads a near wall's depth mostly from the scale of its texture, and each world has
textures of its own (the unseen ones most of all). The memory images are frames at known poses,
and the map design gives the true scan at each of them, so they are labelled examples of the
world's own textures: before a world is localized in, a copy of the network's strip layers (the
part that turns the strips' row features into depths; the row convolution stays shared) is
fine-tuned on them, the images and their mirror images, by full-batch Adam on the network's own
loss (anl_ti/models/depth_scan.py `scan_nll`) with the standard deviations held at the network's:
only the depths adapt, since a copy fitted on these few images would understate its error
elsewhere (through it, Markov grew confident and wrong). It reads the map design and the memory
images with their poses alone: the paper's setting. On twelve validation worlds per texture split
(256 frames each at random poses, not the memory images' poses), the mean absolute log-depth error
of the network alone, 0.150 with the seen textures and 0.330 with the unseen ones, goes to 0.116 and
0.156 adapted on 64 memory images (on 256: 0.121 and 0.158, in four times the time;
docs/paper-setting.md).

Full-batch steps from a fixed start on a fixed set of images: the same world gives the same
weights, so evaluation stays a function of its seed.
"""
import copy
from dataclasses import dataclass

import torch
from torch import nn

from anl_ti.errors import AnlError
from anl_ti.models.depth_scan import DepthScanCNN, read_strips, scan_nll


@dataclass(frozen=True)
class AdaptationConfig:
    steps: int = 50  # full-batch Adam steps
    # Memory images per world (evenly spread over them), each also mirrored: 64 adapt as well as 256
    # (docs/paper-setting.md) in a quarter of the time.
    images: int = 64
    learning_rate: float = 1e-3

    def __post_init__(self):
        if self.steps < 1 or self.images < 1:
            raise AnlError(f"adaptation needs at least one step and one image, got {self.steps} and {self.images}")
        if not self.learning_rate > 0:
            raise AnlError(f"the adaptation's learning rate must be positive, got {self.learning_rate}")


def adapt_strips(model: DepthScanCNN, images: torch.Tensor, log_depth: torch.Tensor,
                 config: AdaptationConfig) -> nn.Module:
    """A copy of `model.strips` fine-tuned on images (N, 60, 108, 3) uint8 with true log depths (N, K)
    and on their mirror images (module docstring); `model` is left as it was."""
    with torch.no_grad():
        features = model.strip_features(torch.cat([images, images.flip(2)]))  # (2N, C h, K)
        _, log_std = read_strips(model.strips, features)
    target = torch.cat([log_depth, log_depth.flip(1)])  # (2N, K)
    strips = copy.deepcopy(model.strips).requires_grad_(True)  # a loaded network's weights are frozen
    optimizer = torch.optim.Adam(strips.parameters(), lr=config.learning_rate)
    with torch.enable_grad():  # begin() may run under no_grad
        for _ in range(config.steps):
            loss = scan_nll(read_strips(strips, features)[0], log_std, target)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
    strips.requires_grad_(False)
    return strips
