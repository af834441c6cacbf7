"""kernels/scan.py against plain NumPy references: the scans ray-cast on occupancy grids, and the
robust scan likelihood at every state."""
import numpy as np
import pytest

from anl_ti.runtime import init_taichi
from kernels.raycast import pose_views
from kernels.scan import RAY_COST_CAP, cast_scans, scan_log_likelihood, scan_planes

MARCH_STEP = 1e-3  # the reference walks each ray in steps this small (in units of the view direction)


@pytest.fixture(scope="module", autouse=True)
def taichi():
    init_taichi()


def marched_depth(occupancy: np.ndarray, row: float, col: float, ray_row: float, ray_col: float) -> float:
    """The depth (along the view direction) at which a ray first enters an occupied cell or leaves the grid,
    found by walking it in small steps: independent of any grid-line arithmetic."""
    rows, cols = occupancy.shape
    t = np.arange(1, 200_000) * MARCH_STEP
    cell_row = np.floor(row + t * ray_row).astype(np.int64)
    cell_col = np.floor(col + t * ray_col).astype(np.int64)
    outside = (cell_row < 0) | (cell_row >= rows) | (cell_col < 0) | (cell_col >= cols)
    blocked = outside.copy()
    inside = ~outside
    blocked[inside] = occupancy[cell_row[inside], cell_col[inside]] != 0
    return float(t[np.argmax(blocked)])


def random_grid(rng, rows=12, cols=15, wall_share=0.25) -> np.ndarray:
    grid = (rng.random((rows, cols)) < wall_share).astype(np.uint8)
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = 1
    return grid


def test_cast_scans_matches_marching():
    rng = np.random.default_rng(3)
    occupancy = np.stack([random_grid(rng), random_grid(rng)])
    planes = scan_planes(8, 1.0)
    count = 40
    world = rng.integers(2, size=count).astype(np.int32)
    positions = np.empty((count, 2))
    for n in range(count):
        free = np.argwhere(occupancy[world[n]] == 0)
        positions[n] = free[rng.integers(len(free))] + rng.uniform(0.05, 0.95, 2)
    angles = rng.uniform(0, 2 * np.pi, count)
    angles[:8] = np.arange(8) * np.pi / 2 % (2 * np.pi)  # the axis-aligned rays of the turns, exactly
    views = pose_views(np.column_stack([positions, angles]))
    out = np.empty((count, len(planes)), dtype=np.float32)
    cast_scans(views, world, occupancy, planes, out)
    for n in range(count):
        for k, plane in enumerate(planes):
            ray_row = views[n, 2] + views[n, 3] * plane
            ray_col = views[n, 3] - views[n, 2] * plane
            expected = marched_depth(occupancy[world[n]], positions[n, 0], positions[n, 1], ray_row, ray_col)
            assert out[n, k] == pytest.approx(expected, abs=2 * MARCH_STEP)


def test_scan_planes_span_the_field_of_view_symmetrically():
    planes = scan_planes(16, np.tan(np.pi / 4))
    assert np.allclose(planes, -planes[::-1])
    assert planes[0] > -1 and planes[-1] < 1 and np.all(np.diff(planes) > 0)


def reference_log_likelihood(mean, inv_var, map_scans, world, support, offset_precision):
    """The module's formula in NumPy: log mean_p exp(-1/2 (prior o^2 + sum_k min(w_k (r_k - o)^2, cap))) with
    o the precision-weighted mean residual shrunk by the prior."""
    residual = mean[:, None, None, :].astype(np.float64) - map_scans[world]  # (B, S, P, K)
    weight = inv_var[:, None, None, :].astype(np.float64)
    offset = (weight * residual).sum(-1, keepdims=True) / (weight.sum(-1, keepdims=True) + offset_precision)
    cost = np.minimum((residual - offset) ** 2 * weight, RAY_COST_CAP).sum(-1) + offset_precision * offset[..., 0] ** 2
    value = np.log(np.mean(np.exp(-0.5 * cost.astype(np.float64)), axis=-1))
    return np.where(support, value, -np.inf)


@pytest.mark.parametrize("offset_precision", [0.0, 4.0, 1e6])
def test_scan_log_likelihood_matches_reference(offset_precision):
    rng = np.random.default_rng(5)
    batch, worlds, states, points, rays = 5, 2, 30, 4, 6
    map_scans = rng.normal(1.0, 0.5, (worlds, states, points, rays)).astype(np.float32)
    world = rng.integers(worlds, size=batch).astype(np.int32)
    mean = rng.normal(1.0, 0.5, (batch, rays)).astype(np.float32)
    mean[0] = map_scans[world[0], 7, 2]  # a perfect match at one point of state 7
    inv_var = rng.uniform(1.0, 30.0, (batch, rays)).astype(np.float32)
    support = rng.random((batch, states)) < 0.7
    support[0, 7] = True
    env, state = (index.astype(np.int32) for index in np.nonzero(support))
    out = np.empty(len(env), dtype=np.float32)
    scan_log_likelihood(mean, inv_var, offset_precision, map_scans, world, env, state, out)
    expected = reference_log_likelihood(mean, inv_var, map_scans, world, support, offset_precision)
    # Where the float64 reference is finite the kernel agrees; its log-sum-exp never underflows.
    assert np.allclose(out, expected[support], rtol=1e-4, atol=1e-3)
    assert out[(env == 0) & (state == 7)][0] >= np.log(1 / points) - 1e-4


def test_one_wrong_ray_costs_at_most_the_cap():
    map_scans = np.zeros((1, 2, 1, 4), dtype=np.float32)
    map_scans[0, 1, 0, 2] = 100.0  # state 1 differs from the prediction on one ray, hugely
    out = np.empty(2, dtype=np.float32)
    scan_log_likelihood(np.zeros((1, 4), np.float32), np.ones((1, 4), np.float32), 1e9, map_scans,
                        np.zeros(1, np.int32), np.zeros(2, np.int32), np.arange(2, dtype=np.int32), out)
    assert out[0] == pytest.approx(0.0, abs=1e-6)
    assert out[1] == pytest.approx(-0.5 * RAY_COST_CAP, abs=1e-5)


def test_an_offset_scan_costs_only_the_prior():
    """A prediction off by a constant in log depth (the whole scan nearer or farther) matches the state's
    shape: it costs the offset's prior, nothing for the rays."""
    rng = np.random.default_rng(9)
    map_scans = rng.normal(1.0, 0.5, (1, 1, 1, 6)).astype(np.float32)
    shifted = (map_scans[0, 0] + 0.4).astype(np.float32)
    out = np.empty(1, dtype=np.float32)
    for precision, expected in ((0.0, 0.0), (2.0, -0.5 * 0.4**2 * 2.0 * 6 / 8)):
        scan_log_likelihood(shifted, np.ones((1, 6), np.float32), precision, map_scans, np.zeros(1, np.int32),
                            np.zeros(1, np.int32), np.zeros(1, np.int32), out)
        assert out[0] == pytest.approx(expected, abs=1e-4)
