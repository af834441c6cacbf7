"""`hog`: a fixed (untrained) descriptor, histograms of oriented gradients, on the memory-image path.

The paper's Markov and AML baselines used ImageNet ResNet-18 features; those weights cannot
be downloaded here, and the installed OpenCV (5.x) no longer ships `cv2.HOGDescriptor`, so
the descriptor is computed here (a Taichi kernel for the cell histograms) with the classic recipe (Dalal and Triggs): grey
frame, [-1, 0, 1] gradients, 9 unsigned orientation bins with linear vote splitting,
12 x 12-pixel cells, 2 x 2-cell blocks at a one-cell stride, each block L2-Hys normalised
(normalise, clip at 0.2, normalise again). On a 60 x 108 frame: 5 x 9 cells, 4 x 8
blocks, 1,152 dims (coarser cells ranked the true state better than the classic 6 x 6:
median 948 against 1223 of 13,584 on 300 poses). The descriptor is mean-centred before the cosine (its entries are
all positive, so raw cosines crowd near 1), then it follows the learned model's path:
exp(k (cos - 1)) at the memory points, with a fixed k, interpolated to every state.
"""
import torch

from anl_ti.perception.base import Perception, check_frames
from anl_ti.perception.known_map import PaperMap, Setting
from anl_ti.perception.memory import MemoryGrid, unit
from kernels import hog as kernels

ORIENTATION_BINS = 9
CELL_PIXELS = 12
BLOCK_CELLS = 2
HYS_CLIP = 0.2
EPSILON = 1e-6
# k of exp(k (cos - 1)): the best mean log posterior of 8 and 16 in anl_ti/bench/perception.py.
HOG_SHARPNESS = 16.0
DESCRIBE_CHUNK = 1024


def _l2(x: torch.Tensor) -> torch.Tensor:
    return x / (x.norm(dim=-1, keepdim=True) + EPSILON)


def hog_descriptors(frames: torch.Tensor) -> torch.Tensor:
    """(N, H, W, 3) uint8 -> (N, D) float32 HOG descriptors (module docstring); the cell histograms
    come from one Taichi launch (kernels/hog.py)."""
    count, height, width, _ = frames.shape
    rows, cols = height // CELL_PIXELS, width // CELL_PIXELS
    cells = torch.empty(count, rows, cols, ORIENTATION_BINS)  # (N, rows, cols, bins)
    if count:
        kernels.cell_histograms(frames.contiguous().view(-1), cells.view(-1), count, height, width, CELL_PIXELS,
                                ORIENTATION_BINS)
    blocks = cells.unfold(1, BLOCK_CELLS, 1).unfold(2, BLOCK_CELLS, 1)  # (N, rows-1, cols-1, bins, 2, 2)
    blocks = blocks.reshape(count, rows - BLOCK_CELLS + 1, cols - BLOCK_CELLS + 1, -1)
    blocks = _l2(_l2(blocks).clamp(max=HYS_CLIP))
    return blocks.flatten(1)


def centred_descriptors(frames: torch.Tensor) -> torch.Tensor:
    """HOG descriptors minus their own mean, in chunks (memory images come by the thousand)."""
    parts = [hog_descriptors(chunk) for chunk in frames.split(DESCRIBE_CHUNK)]
    descriptors = torch.cat(parts) if parts else torch.zeros(0, 1)
    return descriptors - descriptors.mean(dim=1, keepdim=True)


class HogPerception(Perception):
    name = "hog"
    setting = Setting.PAPER  # the memory images alone

    def __init__(self, sharpness: float = HOG_SHARPNESS):
        self.sharpness = sharpness
        self.memory: MemoryGrid | None = None

    def begin(self, known: PaperMap) -> None:
        with torch.no_grad():
            self.memory = MemoryGrid(known, centred_descriptors)

    def likelihood(self, frames, known: PaperMap) -> torch.Tensor:
        self._require_begun(self.memory is not None)
        frames = check_frames(frames, known)
        with torch.no_grad():
            return self.memory.likelihood(centred_descriptors(frames), self.sharpness)

    def likelihood_at(self, frames, known: PaperMap, env: torch.Tensor,
                      state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The likelihood at (env, flat state) pairs (N,) each and each environment's peak over every
        state (B,) (MemoryGrid.likelihood_at)."""
        self._require_begun(self.memory is not None)
        frames = check_frames(frames, known)
        with torch.no_grad():
            return self.memory.likelihood_at(centred_descriptors(frames), self.sharpness, env, state)

    def describe(self, frames: torch.Tensor) -> torch.Tensor:
        return unit(centred_descriptors(frames))
