"""The Maze3D motion model as per-cell transition stencils (see kernels/filter3d.py for the taps).

FORWARD in `anl_ti.envs.maze3d.Maze3D.step`: a step of `step_length` cells along
the orientation plus Gaussian noise of sd `step_noise` of the step along and
across, from a position uniform over the part of the cell where the agent's disc
fits (`random_start`), swept to its first wall contact (`sweep`: no sliding).
Where a cell's mass ends depends only on the walls of its 3 x 4 neighbourhood in
the frame of the motion, its pattern (2^11 of them), so stencils are computed
per pattern by quadrature (`kernels.filter3d.motion_stencils`) and cached for
the process: a batch of new worlds only computes the patterns never seen before. Under the
default model every pattern's stencil is read from anl_ti/data/motion-stencils.npy, the same
quadrature done once (`write_stencil_table`; a test recomputes some and compares bit for bit).

Quadrature (`Quadrature`): a start_points^2 midpoint grid over the cell (points where the disc
does not fit are dropped) times noise_nodes^2 nodes over the two noise components, each at the
midpoints of noise_nodes equal-probability bins (Gauss-Hermite does worse: the
tap is a step function of the noise). Its error against the closed form in the
open is about 1e-3 per tap or less (tests/test_filter3d.py); the sampled-move
test bounds it near walls.
"""
import io
from dataclasses import dataclass
from pathlib import Path
from statistics import NormalDist

import numpy as np
import torch

from anl_ti.conventions import NUM_ORIENTATIONS, ORIENTATION_STEP, WALL
from anl_ti.errors import AnlError
from anl_ti.fileio import atomic_write
from kernels.filter3d import ACROSS_TAPS, ALONG_TAPS, NEIGHBOURHOOD, REACH, TAPS, motion_stencils

# Noise beyond this many sd (probability < 1e-8) may leave the 3x3 stencil window.
NOISE_SPAN = 6.0
# Row 0 of every stencil table: a state that does not move (a wall cell).
NO_MOVE = 0
# Pattern codes fit int16 indices: 2^11 patterns plus the no-move row.
INDEX_DTYPE = torch.int16


@dataclass(frozen=True)
class Quadrature:
    """Resolution of the stencil quadrature: start points per cell side, noise nodes per component."""
    start_points: int = 40
    noise_nodes: int = 16


@dataclass(frozen=True)
class MotionModel:
    step_length: float = 1.0  # cells per FORWARD
    step_noise: float = 0.05  # sd of each displacement component, as a share of the step
    agent_radius: float = 0.25  # cells
    quadrature: Quadrature = Quadrature()

    def __post_init__(self):
        reach = self.step_length * (1.0 + NOISE_SPAN * self.step_noise)
        drift = self.step_length * NOISE_SPAN * self.step_noise
        if not (0 < self.agent_radius < 0.5 and self.step_noise >= 0
                and self.step_length * (1.0 - NOISE_SPAN * self.step_noise) > 0
                and reach + self.agent_radius < max(ALONG_TAPS) and drift + self.agent_radius < max(ACROSS_TAPS)):
            raise AnlError(
                f"the 3x3 motion stencil needs a step of about one cell with small noise and a radius in (0, 0.5); "
                f"got step {self.step_length}, noise {self.step_noise}, radius {self.agent_radius}"
            )

    @classmethod
    def of_env(cls, env) -> "MotionModel":
        """The motion model of an env's config (a Maze3DConfig), or the default one if it has none."""
        config = getattr(env, "config", None)
        if config is None or not hasattr(config, "step_noise"):
            return cls()
        return cls(config.step_length, config.step_noise, config.agent_radius)


_stencil_cache: dict[tuple[MotionModel, int], np.ndarray] = {}
# Every pattern's stencil under the default MotionModel(), computed by `write_stencil_table` (the same
# quadrature, bit for bit): it seeds the cache, so that a process never spends its first batches (about
# 10 s for the 20 test worlds) on the patterns of the default model.
STENCIL_TABLE = Path(__file__).resolve().parents[1] / "data" / "motion-stencils.npy"
PATTERNS = 2 ** len(NEIGHBOURHOOD)
_seeded = False


def noise_nodes(count: int) -> tuple[np.ndarray, np.ndarray]:
    """(G,) standard normal quantiles at the midpoints of G equal-probability bins, and their weights."""
    normal = NormalDist()
    nodes = np.array([normal.inv_cdf((k + 0.5) / count) for k in range(count)])
    return nodes, np.full(count, 1.0 / count)


def _seed_cache() -> None:
    """The default model's stencils from STENCIL_TABLE into the cache, once per process (if it is there)."""
    global _seeded
    if _seeded:
        return
    _seeded = True
    if STENCIL_TABLE.is_file():
        table = np.load(STENCIL_TABLE)  # (PATTERNS, 9) float64
        default = MotionModel()
        for code in range(PATTERNS):
            _stencil_cache.setdefault((default, code), table[code])


def quadrature_stencils(patterns: np.ndarray, model: MotionModel) -> np.ndarray:
    """(P, 9) float64 tap probabilities of the (P,) int32 pattern codes, by quadrature (no cache)."""
    nodes, weights = noise_nodes(model.quadrature.noise_nodes)
    starts = model.quadrature.start_points ** 2
    tap_mass = np.zeros(len(patterns) * starts * TAPS)
    fits = np.zeros(len(patterns) * starts)
    motion_stencils(
        patterns, nodes, weights, tap_mass, fits,
        model.quadrature.start_points, model.step_length, model.step_noise, model.agent_radius,
    )
    tap_mass = tap_mass.reshape(len(patterns), starts, TAPS).sum(axis=1)
    fitted = fits.reshape(len(patterns), starts).sum(axis=1)
    stencils = tap_mass / fitted[:, None]
    return stencils / stencils.sum(axis=1, keepdims=True)  # quadrature weights sum to 1 up to rounding


def write_stencil_table(path: str | Path = STENCIL_TABLE) -> Path:
    """Compute every pattern's stencil under the default model and write them (PATTERNS, 9) to `path`."""
    table = quadrature_stencils(np.arange(PATTERNS, dtype=np.int32), MotionModel())
    buffer = io.BytesIO()
    np.save(buffer, table)
    atomic_write(path, lambda f: f.write(buffer.getvalue()))
    return Path(path)


def pattern_stencils(patterns: np.ndarray, model: MotionModel) -> np.ndarray:
    """(P, 9) float64 tap probabilities of the given (P,) pattern codes (cached per model and pattern)."""
    _seed_cache()
    patterns = np.asarray(patterns, dtype=np.int64).reshape(-1)
    missing = np.array(sorted({int(p) for p in patterns if (model, int(p)) not in _stencil_cache}), dtype=np.int32)
    if len(missing):
        for code, stencil in zip(missing, quadrature_stencils(missing, model)):
            _stencil_cache[(model, int(code))] = stencil
    return np.stack([_stencil_cache[(model, int(p))] for p in patterns]) if len(patterns) else np.zeros((0, TAPS))


def tap_offsets(orientation: int) -> list[tuple[int, int]]:
    """(d_row, d_col) of the 9 taps for one orientation, in tap order."""
    a_row, a_col = ORIENTATION_STEP[orientation]
    p_row, p_col = ORIENTATION_STEP[(orientation - 1) % NUM_ORIENTATIONS]  # to the right of the motion
    return [(i * p_row + j * a_row, i * p_col + j * a_col) for i in ACROSS_TAPS for j in ALONG_TAPS]


def neighbourhood_offsets(orientation: int) -> list[tuple[int, int]]:
    """(d_row, d_col) of the pattern's cells for one orientation, in bit order."""
    a_row, a_col = ORIENTATION_STEP[orientation]
    p_row, p_col = ORIENTATION_STEP[(orientation - 1) % NUM_ORIENTATIONS]
    return [(i * p_row + j * a_row, i * p_col + j * a_col) for i, j in NEIGHBOURHOOD]


def pattern_codes(occupancy: np.ndarray) -> np.ndarray:
    """(B, 4, H, W) int32 pattern code of every state (cells outside the map count as walls)."""
    count, height, width = occupancy.shape
    pad = REACH
    walls = np.pad(occupancy == WALL, ((0, 0), (pad, pad), (pad, pad)), constant_values=True)
    codes = np.zeros((count, NUM_ORIENTATIONS, height, width), dtype=np.int32)
    for o in range(NUM_ORIENTATIONS):
        for bit, (d_row, d_col) in enumerate(neighbourhood_offsets(o)):
            shifted = walls[:, pad + d_row: pad + d_row + height, pad + d_col: pad + d_col + width]
            codes[:, o] |= shifted.astype(np.int32) << bit
    return codes


@dataclass(frozen=True)
class MotionStencil:
    """The FORWARD transition of B worlds: a stencil table and every state's row in it, and the same
    transition seen from the destinations (`incoming`: what the fused step gathers)."""
    pattern_index: torch.Tensor  # (B, 4, H, W) int16, NO_MOVE on walls
    stencils: torch.Tensor  # (P + 1, 9) float32, row NO_MOVE all zero
    stencils64: torch.Tensor  # (P + 1, 9) float64, the same table for float64 beliefs
    incoming_index: torch.Tensor  # (B, 4, H, W) int16 row of `incoming`, NO_MOVE on walls
    incoming: torch.Tensor  # (Q, 9) float32: tap k's weight at the state its source is (dest - tap k)

    def table(self, dtype: torch.dtype) -> torch.Tensor:
        return self.stencils64 if dtype == torch.float64 else self.stencils

    def dense(self, b: int) -> np.ndarray:
        """(4, H, W, 9) float64 tap weights of every state of environment b (for references and tests)."""
        return self.stencils64.numpy()[self.pattern_index[b].numpy().astype(np.int64)]


def incoming_weights(pattern_index: np.ndarray, table: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The transition gathered at its destinations: (B, 4, H, W) int16 index into a (Q, 9) table
    whose row holds, for tap k, the weight with which the state's source dest - tap_offsets(o)[k] sends
    mass along tap k (0 when the source is outside the map or a wall). Maze3D worlds are regular: a
    batch has a few hundred distinct rows, so the table stays in the first-level cache.

    A destination is named by the table rows of its 9 sources; a wall's are all NO_MOVE (it receives
    nothing), and that all-NO_MOVE name, added once, sorts first: row NO_MOVE is all zero."""
    count, orientations, height, width = pattern_index.shape
    pad = REACH
    walls = pattern_index == NO_MOVE  # (B, 4, H, W)
    padded = np.pad(pattern_index.astype(np.int64), ((0, 0), (0, 0), (pad, pad), (pad, pad)), constant_values=NO_MOVE)

    def source_patterns(o: int, k: int) -> np.ndarray:  # (B, H, W) table row of each destination's tap-k source
        d_row, d_col = tap_offsets(o)[k]
        return padded[:, o, pad - d_row: pad - d_row + height, pad - d_col: pad - d_col + width]

    patterns = len(table)
    if patterns ** TAPS < np.iinfo(np.int64).max:  # the 9 source rows as one integer per destination
        keys = np.zeros((count, orientations, height, width), dtype=np.int64)
        for o in range(orientations):
            for k in range(TAPS):
                keys[:, o] += source_patterns(o, k) * patterns ** k
        keys[walls] = NO_MOVE  # NO_MOVE = 0: every digit NO_MOVE
        keys = np.concatenate([[NO_MOVE], keys.reshape(-1)])
        distinct_keys, inverse = (t.numpy() for t in torch.unique(torch.from_numpy(keys), return_inverse=True))
        distinct = (distinct_keys[:, None] // patterns ** np.arange(TAPS, dtype=np.int64)) % patterns  # (Q, 9)
    else:
        sources = np.stack([np.stack([source_patterns(o, k) for k in range(TAPS)], axis=-1)
                            for o in range(orientations)], axis=1)  # (B, 4, H, W, 9)
        sources[walls] = NO_MOVE
        sources = np.concatenate([np.full((1, TAPS), NO_MOVE), sources.reshape(-1, TAPS)])
        distinct, inverse = np.unique(sources, axis=0, return_inverse=True)
    if len(distinct) > np.iinfo(np.int16).max:
        raise AnlError(f"{len(distinct)} distinct incoming stencils do not fit an int16 index")
    rows = table[distinct, np.arange(TAPS)]  # (Q, 9)
    return inverse.reshape(-1)[1:].reshape(pattern_index.shape).astype(np.int16), rows


def build_motion_stencil(occupancy: np.ndarray, model: MotionModel) -> MotionStencil:
    """The stencil of every state of (B, H, W) uint8 worlds (computed once per distinct world)."""
    occupancy = np.ascontiguousarray(occupancy)
    first_of = {}  # a world's bytes -> its index among the distinct ones (a dict: unique(axis=0) sorts slowly)
    world = np.array([first_of.setdefault(grid.tobytes(), len(first_of)) for grid in occupancy], dtype=np.int64)
    occupancy = occupancy[np.unique(world, return_index=True)[1]]  # (U, H, W), in first-seen order
    codes = pattern_codes(occupancy)  # (U, 4, H, W)
    free = np.broadcast_to((occupancy != WALL)[:, None], codes.shape)
    unique, inverse = np.unique(codes[free], return_inverse=True)
    index = np.full(codes.shape, NO_MOVE, dtype=np.int16)
    index[free] = inverse.reshape(-1) + 1
    table = np.zeros((len(unique) + 1, TAPS))
    table[1:] = pattern_stencils(unique, model)
    table64 = torch.from_numpy(table)
    incoming_index, incoming = incoming_weights(index, table)
    return MotionStencil(torch.from_numpy(index[world]), table64.float(), table64,
                         torch.from_numpy(incoming_index[world]), torch.from_numpy(incoming).float())
