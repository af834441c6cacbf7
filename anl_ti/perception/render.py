"""`render`: a model-based reference: the views rendered at every free state, compared pixel by pixel.

Both render perceptions are of the known-world setting (anl_ti/perception/known_map.py): they render
the test world's own textured views, which the paper's agent does not have. A reference of what the
whole world gives, not the paper's problem.

begin(known) renders, with the env's own ray caster, the frames of every free cell in all 4
orientations at the 4 points (0.25 | 0.75, 0.25 | 0.75) of the cell (about 54,000 frames on
a 70 x 70 Maze3D world), and keeps each as a small grey thumbnail: 4 x 4-pixel means of the
luma (60 x 108 -> 15 x 27), mean-centred and scaled to unit length. likelihood(frames, known)
makes the same thumbnail of each frame, takes its cosine (the pixels' correlation) with
every view, one batched matrix product, maps it to exp(k (cos - 1)) with a fixed k, and
averages the 4 points of each state: the likelihood of a pose uniform in the cell, at
every state directly, no memory grid, no interpolation.

Why 4 points and not the centre alone: the agent stands anywhere in its cell, and a view
changes fast with position; near a cell's edge it resembles the neighbour's centre view more
than its own, so centre views alone put the argmax a cell off (Markov 0.74, within one cell
0.85, on 100 validation episodes), 4 points per cell mostly do not (0.89, 0.98).

`render-lcn` is the same with each thumbnail contrast-normalised locally (every thumbnail
pixel minus the mean of its 5 x 5 neighbourhood, over that neighbourhood's standard
deviation) before the mean-centring: light varies slowly across a view and the textures'
edges do not, so what is left is close to the surfaces alone. The office seen with its
lights off against views rendered lit goes from 0.62 to 0.95 (explore, 200 episodes), and
with its lights on from 0.92 to 0.97; on Maze3D both give the same accuracy (0.93).

`render-lcn` also sees each state from a 3 x 3 grid of points (FINE_CELL_POINTS, about
122,000 frames per world): the errors left with the 2 x 2 grid were nearly all a cell off with
the agent within 0.1 of a cell's edge, where the nearest point of its own cell is 0.25 from the
edge, against 0.17 with 3 x 3. On the 1000 test episodes of Maze3D K = 10, seen textures, the shipped policy
goes from 0.939 to 0.962 (within one cell 0.983 to 0.998), at 2.25x the views; `render` keeps
the 2 x 2 grid its figures were measured with.

`render-lcn` renders its views with fewer rays than the env's frames: at VIEW_POOL x VIEW_POOL
pixels per thumbnail pixel (30 x 54, `view_camera`: the same field of view, a quarter of the
rays; the texture's mip level follows the coarser pixels), pooled 2 x 2, while an observed frame
is pooled 4 x 4 as before. A view then matches the frame of its own pose less than exactly (mean
cosine 0.77 at random poses of a test world, against 0.29 for another point of the same cell),
and the evaluation's rendering takes a third of the time: 1000 episodes of the shipped K = 10
policy, seen textures, 220 -> 119 s, accuracy 0.962 -> 0.964 (within one cell 0.998 -> 0.993).
Rendering at the thumbnail's own 15 x 27 (a sixteenth of the rays) lost accuracy (0.985 -> 0.965
on 200 episodes); 30 x 54 did not (0.985 both).

`render-lcn` is a SupportLikelihood (anl_ti/pipeline.py): `likelihood_on(frames, known, support)` gives
the likelihood on the states of the predicted belief's support only, which the filter asks for at
every step after the first. For each world and chunk of its environments the product is then taken
with the views of their supports' union alone, gathered, once that union is under DENSE_SHARE of the
world's states: on the shipped K = 10 policy's 1000 test episodes the union covers every state for
the first two steps, half of them by the sixth, a few hundred to a few thousand states after the
tenth, and the likelihood takes 20 s in place of 50 s. Leaving out the states under 1e-12 of the
peak is an approximation, measured to change nothing that matters through `render-lcn`: ANL's
accuracy moved by at most one episode in a thousand in each of the six Maze3D columns and not at
all on the office, lights on or off, nor did Markov's by more than one. Not so through `render`,
whose thumbnails see the office with its lights off wrong with confidence: the states left out then
often held the truth (Markov 0.556 -> 0.530 there, explore 0.601 -> 0.582, Markov on Maze3D K = 10
0.866 -> 0.859), so `render` is asked for the whole likelihood at every step.

Memory: 405 floats per view, about 88 MB per world at 4 points (200 MB at 9); rendering runs in
chunks of RENDER_CHUNK frames so that at most one chunk of full frames is held at once.
"""
from dataclasses import dataclass, replace
from functools import partial

import numpy as np
import torch

from anl_ti.conventions import FREE, NUM_ORIENTATIONS
from anl_ti.perception.base import Perception, check_frames, env_occupancy, unique_worlds
from anl_ti.perception.known_map import KnownWorld, Setting
from anl_ti.perception.memory import unit
from kernels import hog as thumbnail_kernels
from kernels.raycast import CameraConfig

THUMBNAIL_POOL = 4  # pixels per thumbnail pixel along each axis
VIEW_POOL = 2  # render-lcn's views: rendered at 2 x 2 pixels per thumbnail pixel (module docstring)
RENDER_CHUNK = 16384  # frames per render launch (about 320 MB of 60 x 108 RGB)
POOL_CHUNK = 2048
LIKELIHOOD_CHUNK = 64  # environments per product: 64 x 122,000 cosines (31 MB) at 9 points per cell
DENSE_SHARE = 0.5  # likelihood_on: the share of a world's states from which the whole product is taken
# k of exp(k (cos - 1)): near the best mean log posterior of 10, 20, 30, 40 in anl_ti/bench/perception.py.
RENDER_SHARPNESS = 25.0
CELL_CENTRE = ((0.5, 0.5),)  # where in its cell a state is seen from: (row, col) offsets


def cell_grid(side: int) -> tuple[tuple[float, float], ...]:
    """The (row, col) offsets of a side x side grid of points at the centres of the cell's sub-squares."""
    return tuple(((i + 0.5) / side, (j + 0.5) / side) for i in range(side) for j in range(side))


CELL_POINTS = cell_grid(2)  # (0.25 | 0.75, 0.25 | 0.75)
FINE_CELL_POINTS = cell_grid(3)  # render-lcn's: finer near a cell's edges (module docstring)
# render-lcn: the neighbourhood of the local contrast normalisation, in thumbnail pixels (best of 3, 5, 7,
# 9 on the office, lights off), and the floor of its standard deviation, in grey levels (0-255), that
# keeps flat dark regions from being blown up into noise (1 to 2 best of 0.5 to 8).
CONTRAST_WINDOW = 5
CONTRAST_FLOOR = 1.0


def grey_thumbnails(frames: torch.Tensor, pool: int = THUMBNAIL_POOL) -> torch.Tensor:
    """(N, H, W, 3) uint8 -> (N, H/pool, W/pool) float32 pool x pool-pixel means of the grey value; in
    one Taichi launch (kernels/hog.py), which is what keeps begin() cheap for ~54,000 views."""
    count, height, width, _ = frames.shape
    pooled = torch.empty(count, height // pool, width // pool)  # (N, h, w)
    if count:
        thumbnail_kernels.grey_block_means(frames.contiguous().view(-1), pooled.view(-1), count, height, width, pool)
    return pooled


def thumbnails(frames: torch.Tensor, pool: int = THUMBNAIL_POOL) -> torch.Tensor:
    """(N, H, W, 3) uint8 -> (N, H/pool * W/pool) unit, mean-centred grey thumbnails."""
    return _centred_unit(grey_thumbnails(frames, pool).flatten(1))


def contrast_thumbnails(frames: torch.Tensor, pool: int = THUMBNAIL_POOL) -> torch.Tensor:
    """(N, H, W, 3) uint8, or a grey ray caster's (N, H, W) int32 -> (N, H/pool * W/pool) unit,
    mean-centred, locally contrast-normalised thumbnails; in one Taichi launch (kernels/hog.py)."""
    count, height, width = frames.shape[:3]
    size = (height // pool) * (width // pool)
    pooled, sums, centred, out = (torch.empty(count * size) for _ in range(4))  # (N * h * w,) each
    if count:
        thumbnail_kernels.contrast_thumbnails(frames.contiguous().view(-1), pooled, sums, centred, out,
                                              count, height, width, pool, CONTRAST_WINDOW, CONTRAST_FLOOR,
                                              frames.dim() == 3)
    return out.view(count, size)


def view_camera(camera: CameraConfig, pool: int) -> CameraConfig:
    """The camera whose frames have `pool` x `pool` pixels for each thumbnail pixel of `camera`'s: the same
    field of view and geometry, fewer rays."""
    return replace(camera, height=camera.height // THUMBNAIL_POOL * pool, width=camera.width // THUMBNAIL_POOL * pool)


def _centred_unit(rows: torch.Tensor) -> torch.Tensor:
    return unit(rows - rows.mean(dim=1, keepdim=True))


@dataclass(frozen=True)
class StateViews:
    """A description of the view at every free state of each distinct world of a batch."""

    views: torch.Tensor  # (U, V, R + 1, D): row r of world u seen from point v; the last row is zero (no state)
    state: torch.Tensor  # (U, R) int64 flat state o * H * W + row * W + col of each row; S (spare) on padding
    row: torch.Tensor  # (U, S) int64 the row of every flat state; R (the zero row) on walls
    world: torch.Tensor  # (B,) int64 world of each environment


def state_views(known: KnownWorld, describe, points=CELL_CENTRE, view_pool: int | None = None,
                described=None) -> StateViews:
    """Render every free cell in all 4 orientations from each of `points` (V (row, col) offsets in
    the cell), once per distinct world, and describe each frame: `describe(frames (N, h, w, 3)
    uint8) -> (N, D)`. With `view_pool`, the frames are rendered at `view_camera(the frames' camera,
    view_pool)` instead of the frames' own camera, and grey ((N, h, w) int32, kernels/raycast.py: the
    grey values the RGB frames give, one read a pixel instead of three). `described` maps id(world
    key) to the (V, 4 F, D) descriptions of a world described before with the same arguments: those
    are not rendered again."""
    described = described or {}
    representatives, world = unique_worlds(known)
    occupancy = env_occupancy(known)[representatives]  # (U, H, W)
    _, height, width = occupancy.shape
    camera = known.camera if view_pool is None else view_camera(known.camera, view_pool)
    states = NUM_ORIENTATIONS * height * width
    free = [np.argwhere(grid == FREE) for grid in occupancy]  # (F_u, 2) each
    per_world = max(len(cells) for cells in free) * NUM_ORIENTATIONS
    views = None  # (U, V, R + 1, D), allocated once D is known; written in place, no per-world copies
    state = torch.full((len(free), per_world), states, dtype=torch.int64)
    row = torch.full((len(free), states + 1), per_world, dtype=torch.int64)
    for u, (b, cells) in enumerate(zip(representatives, free)):
        cells = np.repeat(cells, NUM_ORIENTATIONS, axis=0)  # (4 F, 2): each cell in 4 orientations
        orientations = np.tile(np.arange(NUM_ORIENTATIONS), len(cells) // NUM_ORIENTATIONS)
        state[u, : len(cells)] = torch.from_numpy((orientations * height + cells[:, 0]) * width + cells[:, 1])
        row[u].scatter_(0, state[u], torch.arange(per_world))
        for v, point in enumerate(points):
            if id(known.worlds[b]) in described:
                parts = [described[id(known.worlds[b])][v]]
            else:
                parts = []
                for start in range(0, len(cells), RENDER_CHUNK):
                    stop = min(start + RENDER_CHUNK, len(cells))
                    frames = torch.from_numpy(known.render_views(
                        cells[start:stop] + np.asarray(point), orientations[start:stop], np.full(stop - start, b),
                        camera=camera, grey=view_pool is not None))
                    parts += [describe(chunk) for chunk in frames.split(POOL_CHUNK)]
            if views is None:
                views = torch.empty(len(free), len(points), per_world + 1, parts[0].shape[1])
            # One copy per point, after its launches: torch's threads between Taichi launches slow them.
            torch.cat(parts, out=views[u, v, : len(cells)])
        views[u, :, len(cells):] = 0  # padding rows and the zero row (no state)
    return StateViews(views, state, row[:, :states].contiguous(), world)


class RenderPerception(Perception):
    name = "render"
    setting = Setting.KNOWN_WORLD  # renders the world's own textured views
    describe = staticmethod(thumbnails)  # (N, H, W, 3) uint8 -> (N, D) unit rows: a view's and a frame's
    cell_points = CELL_POINTS  # where in its cell each state is seen from, unless `points` is given
    view_pool: int | None = None  # the views' pixels per thumbnail pixel (state_views); None: the env's frames

    def __init__(self, sharpness: float = RENDER_SHARPNESS, points=None):
        self.sharpness = sharpness
        self.points = self.cell_points if points is None else points
        self.views: StateViews | None = None
        self._worlds = []  # the distinct worlds the views were rendered for, in their order

    def begin(self, known: KnownWorld) -> None:
        # A training worker runs several episodes in one world, the evaluator a first episode alone and
        # then the batch that begins with it: the views of a world already described are not rendered again.
        representatives, world = unique_worlds(known)
        distinct = [known.worlds[b] for b in representatives]
        if self.views is not None and _same_worlds(self._worlds, distinct):
            self.views = replace(self.views, world=world)
            return
        pool = THUMBNAIL_POOL if self.view_pool is None else self.view_pool
        with torch.no_grad():
            self.views = state_views(known, partial(self.describe, pool=pool), self.points, self.view_pool,
                                     described=self._described())
        self._worlds = distinct

    def _described(self) -> dict:
        """id(world key) -> the (V, 4 F, D) views of each world of the last begin."""
        if self.views is None:
            return {}
        rows = (self.views.state < self.views.row.shape[1]).sum(dim=1)  # (U,) the states of each world
        return {id(item): self.views.views[u, :, : int(rows[u])] for u, item in enumerate(self._worlds)}

    def likelihood(self, frames, known: KnownWorld) -> torch.Tensor:
        return self._likelihood(frames, known, None)

    def _likelihood(self, frames, known: KnownWorld, support: torch.Tensor | None) -> torch.Tensor:
        self._require_begun(self.views is not None and self.views.world.shape == (known.batch_size,))
        frames = check_frames(frames, known)
        views = self.views
        states = views.row.shape[1]
        with torch.no_grad():
            seen = self.describe(frames)  # (B, D)
            points = views.views.shape[1]  # (U, V, R + 1, D)
            flat = torch.zeros(known.batch_size, states + 1)  # (B, S + 1): the last column takes the padding rows
            for world in range(views.views.shape[0]):
                in_world = (views.world == world).nonzero().squeeze(1)
                world_states = views.state[world]  # (R,) S on padding
                for envs in in_world.split(LIKELIHOOD_CHUNK):  # one product for all V points of b environments
                    rows = None if support is None else self._support_rows(support[envs], world)
                    if rows is None:
                        some_views = views.views[world]  # (V, R + 1, D), no copy
                        rows_states = world_states
                    else:
                        some_views = views.views[world].index_select(1, rows)  # (V, n, D)
                        rows_states = world_states[rows]
                    cosine = seen[envs] @ some_views.view(-1, some_views.shape[-1]).T  # (b, V n)
                    # A pose uniform over the cell's points; in place: b x V x R values a step.
                    likelihood = similarity_exp_(cosine, self.sharpness).view(len(envs), points, -1).mean(1)
                    flat[envs[:, None], rows_states] = likelihood[:, : len(rows_states)]
            likelihood = flat[:, :states].view(known.batch_size, NUM_ORIENTATIONS, *known.maps.shape[1:])
            return likelihood if support is None else likelihood.mul_(support)

    def _support_rows(self, support: torch.Tensor, world: int) -> torch.Tensor | None:
        """(n,) int64 the view rows of world `world`'s states in any of the (b, 4, H, W) supports; None
        where they are DENSE_SHARE of its states or more (the whole product is then cheaper)."""
        row = self.views.row[world]  # (S,) R on walls
        world_rows = int((self.views.state[world] < row.shape[0]).sum())
        rows = row[support.flatten(1).any(dim=0)]
        rows = rows[rows < self.views.state.shape[1]]
        return rows if len(rows) < DENSE_SHARE * world_rows else None


class ContrastRenderPerception(RenderPerception):
    """`render` with locally contrast-normalised thumbnails, seen from FINE_CELL_POINTS: robust to the
    lighting, and finer near a cell's edges (module docstring)."""

    name = "render-lcn"
    describe = staticmethod(contrast_thumbnails)
    cell_points = FINE_CELL_POINTS
    view_pool = VIEW_POOL

    def likelihood_on(self, frames, known: KnownWorld, support: torch.Tensor) -> torch.Tensor:
        """The likelihood at the states of the (B, 4, H, W) bool `support`, 0 elsewhere: for each world and
        chunk of its environments, the products with the views of their supports' union only, where that
        union is under DENSE_SHARE of the world's states (gathering them costs about half of what it saves).
        `render` has no likelihood_on: through its thumbnails a confidently wrong belief is common (the
        office with its lights off), and the states it would leave out held the truth (module docstring)."""
        return self._likelihood(frames, known, support)


def similarity_exp_(cosine: torch.Tensor, sharpness: float) -> torch.Tensor:
    """`similarity_likelihood` in place: exp(k (cos - 1)), overwriting the cosines."""
    return cosine.sub_(1.0).mul_(sharpness).exp_()


def _same_worlds(first, second) -> bool:
    """The same world objects in the same order (worlds are rebuilt, never changed in place)."""
    return len(first) == len(second) and all(a is b for a, b in zip(first, second))
