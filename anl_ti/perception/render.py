"""`render`: a model-based reference: the view rendered at every free state, compared pixel by pixel.

begin(env) renders the frame at the centre of every free cell in all 4 orientations
(about 13,600 frames on a 70 x 70 Maze3D world) with the env's own ray caster, and keeps
each as a small grey thumbnail: 4 x 4-pixel means of the luma (60 x 108 -> 15 x 27),
mean-centred and scaled to unit length. likelihood(frames, env) makes the same thumbnail
of each frame and takes its cosine (the pixels' correlation) with every state's, one
batched matrix product, mapped to exp(k (cos - 1)) with a fixed k: a likelihood at every
state directly, no memory grid, no interpolation. It is what a perfect map of the
textures gives, so it bounds what a perceptual model can reach from one view.

Memory: 405 floats per state, about 22 MB per world; rendering runs in chunks of
RENDER_CHUNK frames so that at most one chunk of full frames is held at once.
"""
import numpy as np
import torch

from anl_ti.conventions import NUM_ORIENTATIONS
from anl_ti.models.perception3d import similarity_likelihood
from anl_ti.perception.base import Perception, check_frames, env_occupancy
from anl_ti.perception.hog import GREY_WEIGHTS
from anl_ti.perception.memory import unit

THUMBNAIL_POOL = 4  # pixels per thumbnail pixel along each axis
RENDER_CHUNK = 16384  # frames per render launch (about 320 MB of 60 x 108 RGB)
POOL_CHUNK = 2048
# k of exp(k (cos - 1)): near the best mean log posterior of 10, 20, 30, 40 in anl_ti/bench/perception.py.
RENDER_SHARPNESS = 25.0


def thumbnails(frames: torch.Tensor) -> torch.Tensor:
    """(N, H, W, 3) uint8 -> (N, H/4 * W/4) unit, mean-centred grey thumbnails."""
    count, height, width, _ = frames.shape
    rows, cols = height // THUMBNAIL_POOL, width // THUMBNAIL_POOL
    grey = frames[:, : rows * THUMBNAIL_POOL, : cols * THUMBNAIL_POOL].float() @ torch.tensor(GREY_WEIGHTS)
    pooled = grey.reshape(count, rows, THUMBNAIL_POOL, cols, THUMBNAIL_POOL).mean(dim=(2, 4)).flatten(1)
    return unit(pooled - pooled.mean(dim=1, keepdim=True))


class RenderPerception(Perception):
    name = "render"

    def __init__(self, sharpness: float = RENDER_SHARPNESS):
        self.sharpness = sharpness
        self.views: torch.Tensor | None = None  # (B, S, D) thumbnails of every free state, zero padding
        self.state: torch.Tensor | None = None  # (B, S) int64 flat state o * H * W + row * W + col; spare on padding
        self.states = 0  # 4 * H * W
        self.grid_shape = (0, 0)

    def begin(self, env) -> None:
        occupancy = env_occupancy(env)
        batch, height, width = occupancy.shape
        camera = env.config.camera
        free = [np.argwhere(grid == 0) for grid in occupancy]  # (F_b, 2) each
        per_world = max(len(cells) for cells in free) * NUM_ORIENTATIONS
        self.states = NUM_ORIENTATIONS * height * width
        self.grid_shape = (height, width)
        dims = (camera.height // THUMBNAIL_POOL) * (camera.width // THUMBNAIL_POOL)
        self.views = torch.zeros(batch, per_world, dims)
        self.state = torch.full((batch, per_world), self.states, dtype=torch.int64)
        for b, cells in enumerate(free):
            cells = np.repeat(cells, NUM_ORIENTATIONS, axis=0)  # (4 F, 2): each cell in 4 orientations
            orientations = np.tile(np.arange(NUM_ORIENTATIONS), len(cells) // NUM_ORIENTATIONS)
            self.state[b, : len(cells)] = torch.from_numpy((orientations * height + cells[:, 0]) * width + cells[:, 1])
            for start in range(0, len(cells), RENDER_CHUNK):
                stop = min(start + RENDER_CHUNK, len(cells))
                poses = env._render_poses(cells[start:stop] + 0.5, orientations[start:stop])
                frames = torch.empty(stop - start, camera.height, camera.width, 3, dtype=torch.uint8)
                env.renderer.render(poses, env.scenes, world_index=np.full(stop - start, b), out=frames)
                self.views[b, start:stop] = torch.cat([thumbnails(chunk) for chunk in frames.split(POOL_CHUNK)])

    def likelihood(self, frames, env) -> torch.Tensor:
        self._require_begun(self.views is not None and self.views.shape[0] == env.batch_size)
        frames = check_frames(frames, env)
        with torch.no_grad():
            cosine = torch.bmm(self.views, thumbnails(frames).unsqueeze(-1)).squeeze(-1)  # (B, S)
            values = similarity_likelihood(cosine, self.sharpness) * (self.state < self.states)
            batch = values.shape[0]
            flat = torch.zeros(batch, self.states + 1).scatter_add_(1, self.state, values)
            return flat[:, : self.states].view(batch, NUM_ORIENTATIONS, *self.grid_shape)
