"""Wall-aware interpolation weights against a plain-Python reference; the Function's gradients."""
from fractions import Fraction

import numpy as np
import pytest
import torch

from anl_ti.conventions import NUM_ORIENTATIONS
from anl_ti.errors import AnlError
from anl_ti.perception.interpolation import (
    build_interpolation,
    free_regions,
    interpolate_memory,
    interpolate_memory_at,
    interpolation_weights,
    memory_grid_shape,
)

STRIDE = 4


def touches(start, delta, cell):
    """Exact slab test: the segment start + t delta (t in [0, 1]) meets the closed unit square at cell."""
    low, high = Fraction(0), Fraction(1)
    for origin, step, edge in zip(start, delta, cell):
        if step == 0:
            if not edge <= origin <= edge + 1:
                return False
        else:
            t_a, t_b = (edge - origin) / step, (edge + 1 - origin) / step
            low, high = max(low, min(t_a, t_b)), min(high, max(t_a, t_b))
    return low <= high


def in_sight(grid, cell, point):
    (row, col), (to_row, to_col) = cell, point
    start = (Fraction(2 * row + 1, 2), Fraction(2 * col + 1, 2))
    delta = (Fraction(to_row - row), Fraction(to_col - col))
    for r in range(min(row, to_row), max(row, to_row) + 1):
        for c in range(min(col, to_col), max(col, to_col) + 1):
            if grid[r, c] and touches(start, delta, (r, c)):
                return False
    return True


def reference_weights(occupancy, stride):
    """(B, H, W, Hm * Wm) dense weights by the rule of kernels/interp3d.py, in plain Python."""
    batch, height, width = occupancy.shape
    rows, cols = memory_grid_shape(height, width, stride)
    regions = free_regions(occupancy)
    dense = np.zeros((batch, height, width, rows * cols))
    for b, grid in enumerate(occupancy):
        points = [(i, j) for i in range(rows) for j in range(cols) if not grid[i * stride, j * stride]]
        for row, col in zip(*np.nonzero(grid == 0)):
            top, left = row // stride, col // stride
            share_row, share_col = (row - top * stride) / stride, (col - left * stride) / stride
            for i, j, bilinear in [
                (top, left, (1 - share_row) * (1 - share_col)), (top, left + 1, (1 - share_row) * share_col),
                (top + 1, left, share_row * (1 - share_col)), (top + 1, left + 1, share_row * share_col),
            ]:
                if bilinear > 0 and (i, j) in points and in_sight(grid, (row, col), (i * stride, j * stride)):
                    dense[b, row, col, i * cols + j] = bilinear
            total = dense[b, row, col].sum()
            if total > 0:
                dense[b, row, col] /= total
                continue
            by_distance = sorted(points, key=lambda p: ((p[0] * stride - row) ** 2 + (p[1] * stride - col) ** 2, p))
            visible = [p for p in by_distance if in_sight(grid, (row, col), (p[0] * stride, p[1] * stride))]
            same_region = [p for p in by_distance if regions[b, p[0] * stride, p[1] * stride] == regions[b, row, col]]
            chosen = (visible or same_region or [None])[0]
            if chosen is not None:
                dense[b, row, col, chosen[0] * cols + chosen[1]] = 1.0
    return dense


def dense_from(index, weight, points):
    """(B, H, W, points) from the kernel's sparse (index, weight)."""
    batch, height, width, corners = index.shape
    dense = np.zeros((batch, height, width, points))
    b, r, c, _ = np.meshgrid(*[np.arange(n) for n in index.shape], indexing="ij")
    np.add.at(dense, (b, r, c, index.numpy().astype(np.int64)), weight.numpy().astype(np.float64))
    return dense


def corridors_one_wall_apart():
    """Two east-west corridors separated by one wall row, memory rows on both sides, and a pocket."""
    grid = np.ones((1, 13, 17), dtype=np.uint8)
    grid[0, 1:6, 1:16] = 0  # corridor A: rows 1..5 (memory row 4)
    grid[0, 7:12, 1:16] = 0  # corridor B: rows 7..11, wall row 6 between (memory row 8)
    grid[0, 10, 14] = 1  # a pillar hiding memory point (8, 12) from cell (11, 15)
    return grid


def random_walls(seed, shape=(3, 15, 18), density=0.3):
    rng = np.random.default_rng(seed)
    return (rng.random(shape) < density).astype(np.uint8)


@pytest.mark.parametrize("occupancy", [corridors_one_wall_apart(), random_walls(0), random_walls(1, density=0.45)])
def test_weights_match_the_reference(occupancy):
    index, weight = interpolation_weights(occupancy, STRIDE)
    rows, cols = memory_grid_shape(*occupancy.shape[1:], STRIDE)
    assert index.shape == weight.shape == (*occupancy.shape, 4)
    assert index.dtype == torch.int32 and weight.dtype == torch.float32
    np.testing.assert_allclose(dense_from(index, weight, rows * cols), reference_weights(occupancy, STRIDE), atol=1e-6)


def test_a_memory_point_behind_the_wall_between_corridors_never_contributes():
    occupancy = corridors_one_wall_apart()
    index, weight = interpolation_weights(occupancy, STRIDE)
    rows, cols = memory_grid_shape(13, 17, STRIDE)
    dense = dense_from(index, weight, rows * cols)[0].reshape(13, 17, rows, cols)
    # Row 5 lies between memory rows 4 (corridor A) and 8 (corridor B, behind the wall row 6).
    assert np.all(dense[5, 1:16, 2, :] == 0)
    assert np.allclose(dense[5, 1:16].sum(axis=(1, 2)), 1)
    # Row 7 reads only corridor B.
    assert np.all(dense[7, 1:16, 1, :] == 0)
    # Cell (11, 15) sees none of its corners (the pillar, the border): the nearest visible point, weight 1.
    assert np.isclose(dense[11, 15].max(), 1) and dense[11, 15, 2, 3] == 0
    # Walls read nothing; every free cell's weights sum to one (every region has a memory point).
    assert np.all(dense[occupancy[0] == 1] == 0)
    assert np.allclose(dense[occupancy[0] == 0].sum(axis=(1, 2)), 1)


def test_a_cell_that_sees_no_memory_point_reads_the_nearest_one_of_its_region():
    occupancy = np.ones((1, 9, 13), dtype=np.uint8)
    occupancy[0, 4, 1:12] = 0  # memory points (4, 4) and (4, 8)
    occupancy[0, 4:8, 11] = 0  # down ...
    occupancy[0, 7, 5:12] = 0  # ... and back west, behind the wall rows 5 and 6
    index, weight = interpolation_weights(occupancy, STRIDE)
    _, cols = memory_grid_shape(9, 13, STRIDE)
    assert weight[0, 7, 5, 0] == 1 and index[0, 7, 5, 0] == 1 * cols + 1  # (4, 4): 10 squared, (4, 8): 18


def test_a_region_without_memory_points_reads_nothing():
    occupancy = np.ones((1, 9, 9), dtype=np.uint8)
    occupancy[0, 1:4, 1:8] = 0  # has memory points (row 0 is wall, but (4, 4) ...)
    occupancy[0, 4, 4] = 0
    occupancy[0, 6:8, 1:3] = 0  # a pocket holding no memory point
    _, weight = interpolation_weights(occupancy, STRIDE)
    assert torch.all(weight[0, 6:8, 1:3] == 0)
    assert torch.allclose(weight[0, 1:4, 1:8].sum(-1), torch.ones(3, 7))


def reference_interpolate(values, index, weight):
    """(B, 4, P), (B, H, W, 4) x2 -> (B, 4, H, W) with torch gathers (autograd by torch)."""
    batch, height, width, corners = index.shape
    flat_index = index.long().reshape(batch, 1, -1).expand(-1, NUM_ORIENTATIONS, -1)  # (B, 4, H*W*4)
    gathered = torch.gather(values, 2, flat_index).reshape(batch, NUM_ORIENTATIONS, height, width, corners)
    return (gathered * weight.to(values.dtype)[:, None]).sum(-1)


def test_forward_and_backward_match_torch_in_float32():
    occupancy = random_walls(2, (2, 15, 18))
    weights = build_interpolation(occupancy, STRIDE)
    points = weights.memory_shape[0] * weights.memory_shape[1]
    values = torch.rand(2, NUM_ORIENTATIONS, points, requires_grad=True)
    grad = torch.randn(2, NUM_ORIENTATIONS, 15, 18)
    out = interpolate_memory(values, weights.index, weights.weight)
    (kernel_grad,) = torch.autograd.grad(out, values, grad)
    expected = reference_interpolate(values, weights.index, weights.weight)
    (expected_grad,) = torch.autograd.grad(expected, values, grad)
    assert out.shape == (2, NUM_ORIENTATIONS, 15, 18) and out.dtype == torch.float32
    torch.testing.assert_close(out, expected)
    torch.testing.assert_close(kernel_grad, expected_grad)
    assert torch.all(out.detach().permute(0, 2, 3, 1)[torch.from_numpy(occupancy == 1)] == 0)


def test_gradcheck_in_float64():
    occupancy = corridors_one_wall_apart()
    weights = build_interpolation(occupancy, STRIDE)
    points = weights.memory_shape[0] * weights.memory_shape[1]
    values = torch.rand(1, NUM_ORIENTATIONS, points, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda v: interpolate_memory(v, weights.index, weights.weight), (values,))


def test_environments_sharing_a_world_read_its_weights():
    """world = [1, 0, 1] over two worlds' weights equals each environment with its own copy of them."""
    occupancy = random_walls(4, (2, 13, 11))
    weights = build_interpolation(occupancy, STRIDE)
    points = weights.memory_shape[0] * weights.memory_shape[1]
    world = torch.tensor([1, 0, 1])
    values = torch.rand(3, NUM_ORIENTATIONS, points, dtype=torch.float64, requires_grad=True)
    shared = interpolate_memory(values, weights.index, weights.weight, world)
    own = reference_interpolate(values, weights.index[world], weights.weight[world])
    torch.testing.assert_close(shared, own)
    assert torch.autograd.gradcheck(lambda v: interpolate_memory(v, weights.index, weights.weight, world), (values,))
    with pytest.raises(AnlError, match="world indices"):
        interpolate_memory(values, weights.index, weights.weight, torch.tensor([0, 2, 1]))


def test_values_at_pairs_are_the_dense_values_there_bit_for_bit():
    occupancy = random_walls(5, (2, 13, 11))
    weights = build_interpolation(occupancy, STRIDE)
    points = weights.memory_shape[0] * weights.memory_shape[1]
    world = torch.tensor([1, 0, 1])
    values = torch.rand(3, NUM_ORIENTATIONS, points)
    dense = interpolate_memory(values, weights.index, weights.weight, world).flatten(1)  # (3, S)
    generator = torch.Generator().manual_seed(0)
    env = torch.randint(0, 3, (500,), generator=generator)
    state = torch.randint(0, dense.shape[1], (500,), generator=generator)
    at = interpolate_memory_at(values, weights.index, weights.weight, world, env, state)
    assert torch.equal(at, dense[env, state])
    assert len(interpolate_memory_at(values, weights.index, weights.weight, world, env[:0], state[:0])) == 0


def test_bad_shapes_are_one_line_errors():
    index, weight = interpolation_weights(random_walls(3, (1, 9, 9)), STRIDE)
    with pytest.raises(AnlError, match="memory values"):
        interpolate_memory(torch.zeros(1, 3, 9), index, weight)
    with pytest.raises(AnlError, match="memory points"):
        interpolate_memory(torch.zeros(1, NUM_ORIENTATIONS, 2), index, weight)
    with pytest.raises(AnlError, match="occupancy"):
        interpolation_weights(np.zeros((9, 9), dtype=np.uint8), STRIDE)
