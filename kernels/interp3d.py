"""Wall-aware bilinear interpolation from a stride-s memory grid to every cell, forward and backward.

Memory points sit at the free cells (i * s, j * s) of an (H, W) grid; the memory
grid is (Hm, Wm) = (ceil(H / s), ceil(W / s)) points per orientation and a point
on a wall cell does not exist. A cell (r, c) reads the four memory points around
it, (floor(r / s) + {0, 1}, floor(c / s) + {0, 1}), with bilinear weights of its
centre between theirs. A corner counts only if it exists and the straight segment
from the cell's centre to the point's centre touches no wall cell (touching at an
edge or a corner counts as touching, so no line slips through two walls that meet
at a corner); the weights are renormalised over the corners that count. When none
counts, the cell takes the nearest visible memory point (weight 1); when no memory
point at all is visible, the nearest one by straight distance in the cell's
connected free region (4-connected, `region` below); when that region has no memory
point either, all weights are 0 (the likelihood there is 0). Ties between equally
near points go to the lowest memory index (row-major). Wall cells get weight 0.

Logical shapes (all arrays flat, row-major):
  occupancy   (B, H, W)          uint8, nonzero = wall
  region      (B, H, W)          int32, connected free region label of each cell
  index       (B, H, W, 4)       int32 into the Hm * Wm grid (0 where the weight is 0)
  weight      (B, H, W, 4)       float, sums to 1 over the 4 at free cells that have a point
  values      (B, 4, Hm * Wm)    float, one memory grid per orientation
  out         (B, 4, H, W)       float
`interpolate` and `interpolate_adjoint` are generic in the float type (float32 in
use, float64 for gradcheck); index and weight are shared by the 4 orientations.
"""
from anl_ti.conventions import NUM_ORIENTATIONS
from anl_ti.runtime import ti

CORNERS = 4
FLAT = ti.types.ndarray(ndim=1)
FLAT_U8 = ti.types.ndarray(dtype=ti.u8, ndim=1)
FLAT_I32 = ti.types.ndarray(dtype=ti.i32, ndim=1)
FLAT_F32 = ti.types.ndarray(dtype=ti.f32, ndim=1)
# Segment parameters t of distinct grid crossings differ by at least 1 / (2 H W)^2
# (rationals with small denominators), far above float32 error: this slack makes
# "touches" exact without letting a near miss count.
TOUCH_SLACK = 1e-6
NO_POINT = -1


@ti.func
def is_wall(occupancy: ti.template(), b, row, col, height, width):
    """A wall cell or outside the grid."""
    wall = True
    if 0 <= row < height and 0 <= col < width:
        wall = occupancy[(b * height + row) * width + col] != 0
    return wall


@ti.func
def segment_touches_cell(start_row, start_col, delta_row, delta_col, cell_row, cell_col):
    """The segment start + t * delta, t in [0, 1], meets the closed square of the cell (slab test)."""
    t_low = 0.0
    t_high = 1.0
    touches = True
    for axis in ti.static(range(2)):
        origin = start_row if axis == 0 else start_col
        delta = delta_row if axis == 0 else delta_col
        low = ti.cast(cell_row if axis == 0 else cell_col, ti.f32)
        if delta == 0.0:
            if origin < low or origin > low + 1.0:
                touches = False
        else:
            t_a = (low - origin) / delta
            t_b = (low + 1.0 - origin) / delta
            t_low = ti.max(t_low, ti.min(t_a, t_b))
            t_high = ti.min(t_high, ti.max(t_a, t_b))
    return touches and t_low <= t_high + TOUCH_SLACK


@ti.func
def line_of_sight(occupancy: ti.template(), b, row, col, to_row, to_col, height, width):
    """No wall cell touches the segment between the centres of cells (row, col) and (to_row, to_col)."""
    start_row = row + 0.5
    start_col = col + 0.5
    delta_row = ti.cast(to_row - row, ti.f32)
    delta_col = ti.cast(to_col - col, ti.f32)
    clear = True
    for cell_row in range(ti.min(row, to_row), ti.max(row, to_row) + 1):
        for cell_col in range(ti.min(col, to_col), ti.max(col, to_col) + 1):
            if clear and is_wall(occupancy, b, cell_row, cell_col, height, width):
                if segment_touches_cell(start_row, start_col, delta_row, delta_col, cell_row, cell_col):
                    clear = False
    return clear


@ti.func
def memory_point_exists(occupancy: ti.template(), b, i, j, stride, height, width):
    return i * stride < height and j * stride < width and not is_wall(occupancy, b, i * stride, j * stride, height, width)


@ti.kernel
def interpolation_weights(
    occupancy: FLAT_U8, region: FLAT_I32, index: FLAT_I32, weight: FLAT_F32,
    batch: ti.i32, height: ti.i32, width: ti.i32, stride: ti.i32,
):
    """index, weight (B, H, W, 4): the wall-aware bilinear weights of the module docstring."""
    memory_rows = (height + stride - 1) // stride
    memory_cols = (width + stride - 1) // stride
    for b, row, col in ti.ndrange(batch, height, width):
        base = ((b * height + row) * width + col) * CORNERS
        for k in ti.static(range(CORNERS)):
            index[base + k] = 0
            weight[base + k] = 0.0
        if not is_wall(occupancy, b, row, col, height, width):
            top = row // stride
            left = col // stride
            share_row = (row - top * stride) / stride
            share_col = (col - left * stride) / stride
            total = 0.0
            for k in ti.static(range(CORNERS)):
                i = top + k // 2
                j = left + k % 2
                bilinear = (share_row if k // 2 else 1.0 - share_row) * (share_col if k % 2 else 1.0 - share_col)
                if bilinear > 0.0 and memory_point_exists(occupancy, b, i, j, stride, height, width):
                    if line_of_sight(occupancy, b, row, col, i * stride, j * stride, height, width):
                        index[base + k] = i * memory_cols + j
                        weight[base + k] = bilinear
                        total += bilinear
            if total > 0.0:
                for k in ti.static(range(CORNERS)):
                    weight[base + k] /= total
            else:
                own_region = region[(b * height + row) * width + col]
                nearest_visible = NO_POINT
                nearest_in_region = NO_POINT
                visible_distance = 0
                region_distance = 0
                for point in range(memory_rows * memory_cols):
                    i = point // memory_cols
                    j = point % memory_cols
                    if memory_point_exists(occupancy, b, i, j, stride, height, width):
                        d_row = i * stride - row
                        d_col = j * stride - col
                        distance = d_row * d_row + d_col * d_col  # squared, exact in integers
                        if region[(b * height + i * stride) * width + j * stride] == own_region:
                            if nearest_in_region == NO_POINT or distance < region_distance:
                                nearest_in_region = point
                                region_distance = distance
                        if nearest_visible == NO_POINT or distance < visible_distance:
                            if line_of_sight(occupancy, b, row, col, i * stride, j * stride, height, width):
                                nearest_visible = point
                                visible_distance = distance
                chosen = nearest_visible
                if chosen == NO_POINT:
                    chosen = nearest_in_region
                if chosen != NO_POINT:
                    index[base] = chosen
                    weight[base] = 1.0


@ti.kernel
def interpolate(
    values: FLAT, index: FLAT_I32, weight: FLAT, world: FLAT_I32, out: FLAT,
    batch: ti.i32, cells: ti.i32, points: ti.i32,
):
    """out[b, o, cell] = sum_k weight[w, cell, k] * values[b, o, index[w, cell, k]] with w = world[b]
    (environments in one world share its weights); a cell's weights are read once for its 4 orientations."""
    for b, cell in ti.ndrange(batch, cells):
        base = (world[b] * cells + cell) * CORNERS
        for o in ti.static(range(NUM_ORIENTATIONS)):
            out[(b * NUM_ORIENTATIONS + o) * cells + cell] = corner_sum(
                values, index, weight, base, (b * NUM_ORIENTATIONS + o) * points)


@ti.func
def corner_sum(values: ti.template(), index: ti.template(), weight: ti.template(), base, source):
    """sum_k weight[base + k] * values[source + index[base + k]], in corner order: `interpolate` and
    `interpolate_at` add alike, so their values agree to the bit."""
    total = weight[base] * values[source + index[base]]  # a local of the arrays' float type
    for k in ti.static(range(1, CORNERS)):
        total += weight[base + k] * values[source + index[base + k]]
    return total


@ti.kernel
def interpolate_at(
    values: FLAT, index: FLAT_I32, weight: FLAT, world: FLAT_I32, env: FLAT_I32, state: FLAT_I32, out: FLAT,
    pairs: ti.i32, cells: ti.i32, points: ti.i32,
):
    """out[n] = `interpolate`'s out[env[n], state[n]] (state flat over (4, H, W)), the same to the bit
    (`corner_sum`): a narrowed belief asks for a few states of each environment."""
    for n in range(pairs):
        b = env[n]
        o = state[n] // cells
        cell = state[n] % cells
        out[n] = corner_sum(values, index, weight, (world[b] * cells + cell) * CORNERS,
                            (b * NUM_ORIENTATIONS + o) * points)


@ti.kernel
def interpolate_adjoint(
    grad_out: FLAT, index: FLAT_I32, weight: FLAT, world: FLAT_I32, grad_values: FLAT,
    batch: ti.i32, cells: ti.i32, points: ti.i32,
):
    """The transpose of `interpolate`: grad_values[b, o, index] += weight * grad_out[b, o, cell].
    grad_values must be zero on entry. One environment per task, so the scatter is a plain
    read-add-write (`a = a + x`; `a += x` on an array would be an atomic add) in a fixed order."""
    for b in range(batch):
        for cell in range(cells):
            base = (world[b] * cells + cell) * CORNERS
            for o in ti.static(range(NUM_ORIENTATIONS)):
                gradient = grad_out[(b * NUM_ORIENTATIONS + o) * cells + cell]
                target = (b * NUM_ORIENTATIONS + o) * points
                for k in ti.static(range(CORNERS)):
                    point = target + index[base + k]
                    grad_values[point] = grad_values[point] + weight[base + k] * gradient
