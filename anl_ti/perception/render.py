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
from dataclasses import dataclass

import numpy as np
import torch

from anl_ti.conventions import FREE, NUM_ORIENTATIONS
from anl_ti.models.perception3d import similarity_likelihood
from anl_ti.perception.base import Perception, check_frames, env_occupancy, unique_worlds
from kernels.hog import grey_block_means
from anl_ti.perception.memory import unit

THUMBNAIL_POOL = 4  # pixels per thumbnail pixel along each axis
RENDER_CHUNK = 16384  # frames per render launch (about 320 MB of 60 x 108 RGB)
POOL_CHUNK = 2048
# k of exp(k (cos - 1)): near the best mean log posterior of 10, 20, 30, 40 in anl_ti/bench/perception.py.
RENDER_SHARPNESS = 25.0


def thumbnails(frames: torch.Tensor) -> torch.Tensor:
    """(N, H, W, 3) uint8 -> (N, H/4 * W/4) unit, mean-centred grey thumbnails; the block means in
    one Taichi launch (kernels/hog.py), which is what keeps begin() cheap for ~13,600 views."""
    count, height, width, _ = frames.shape
    pooled = torch.empty(count, (height // THUMBNAIL_POOL) * (width // THUMBNAIL_POOL))  # (N, D)
    if count:
        grey_block_means(frames.contiguous().view(-1), pooled.view(-1), count, height, width, THUMBNAIL_POOL)
    return unit(pooled - pooled.mean(dim=1, keepdim=True))


@dataclass(frozen=True)
class StateViews:
    """A description of the view at every free state of each distinct world of a batch."""

    views: torch.Tensor  # (U, R + 1, D): row r of world u; the last row is zero (no state)
    state: torch.Tensor  # (U, R) int64 flat state o * H * W + row * W + col of each row; S (spare) on padding
    row: torch.Tensor  # (U, S) int64 the row of every flat state; R (the zero row) on walls
    world: torch.Tensor  # (B,) int64 world of each environment


def state_views(env, describe) -> StateViews:
    """Render the centre of every free cell in all 4 orientations, once per distinct world, and
    describe each frame: `describe(frames (N, h, w, 3) uint8) -> (N, D)`."""
    representatives, world = unique_worlds(env)
    occupancy = env_occupancy(env)[representatives]  # (U, H, W)
    _, height, width = occupancy.shape
    camera = env.config.camera
    states = NUM_ORIENTATIONS * height * width
    free = [np.argwhere(grid == FREE) for grid in occupancy]  # (F_u, 2) each
    per_world = max(len(cells) for cells in free) * NUM_ORIENTATIONS
    described = []
    state = torch.full((len(free), per_world), states, dtype=torch.int64)
    for u, (b, cells) in enumerate(zip(representatives, free)):
        cells = np.repeat(cells, NUM_ORIENTATIONS, axis=0)  # (4 F, 2): each cell in 4 orientations
        orientations = np.tile(np.arange(NUM_ORIENTATIONS), len(cells) // NUM_ORIENTATIONS)
        state[u, : len(cells)] = torch.from_numpy((orientations * height + cells[:, 0]) * width + cells[:, 1])
        parts = []
        for start in range(0, len(cells), RENDER_CHUNK):
            stop = min(start + RENDER_CHUNK, len(cells))
            poses = env._render_poses(cells[start:stop] + 0.5, orientations[start:stop])
            frames = torch.empty(stop - start, camera.height, camera.width, 3, dtype=torch.uint8)
            env.renderer.render(poses, env.scenes, world_index=np.full(stop - start, b), out=frames)
            parts += [describe(chunk) for chunk in frames.split(POOL_CHUNK)]
        described.append(torch.cat(parts))
    views = torch.zeros(len(free), per_world + 1, described[0].shape[1])
    row = torch.full((len(free), states + 1), per_world, dtype=torch.int64)
    for u, rows in enumerate(described):
        views[u, : len(rows)] = rows
        row[u].scatter_(0, state[u], torch.arange(per_world))
    return StateViews(views, state, row[:, :states].contiguous(), world)


class RenderPerception(Perception):
    name = "render"

    def __init__(self, sharpness: float = RENDER_SHARPNESS):
        self.sharpness = sharpness
        self.views: StateViews | None = None

    def begin(self, env) -> None:
        with torch.no_grad():
            self.views = state_views(env, thumbnails)

    def likelihood(self, frames, env) -> torch.Tensor:
        self._require_begun(self.views is not None and self.views.world.shape == (env.batch_size,))
        frames = check_frames(frames, env)
        views = self.views
        states = views.row.shape[1]
        with torch.no_grad():
            seen = thumbnails(frames)  # (B, D)
            values = torch.empty(env.batch_size, views.state.shape[1])  # (B, R)
            for world in range(views.views.shape[0]):  # one product per world
                rows = (views.world == world).nonzero().squeeze(1)
                values[rows] = similarity_likelihood(seen[rows] @ views.views[world, :-1].T, self.sharpness)
            state = views.state[views.world]  # (B, R)
            flat = torch.zeros(env.batch_size, states + 1).scatter_add_(1, state, values * (state < states))
            return flat[:, :states].view(env.batch_size, NUM_ORIENTATIONS, *env_occupancy(env).shape[1:])

    def describe(self, frames: torch.Tensor) -> torch.Tensor:
        return thumbnails(frames)
