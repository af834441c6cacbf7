"""Histograms of oriented gradients per cell, for B frames in one launch (anl_ti/perception/hog.py),
and the grey block means and contrast normalisation of the `render` perceptions' thumbnails
(anl_ti/perception/render.py).

For each cell of each frame (the outer, parallel loop) every pixel's grey value gradient
([-1, 0, 1] in each direction, 0 on the frame's border rows or columns) votes
its magnitude into the two unsigned orientation bins nearest its angle, split
linearly. Arrays are flat:
  frames  (N, H, W, 3) uint8 RGB
  cells   (N, rows, cols, bins) float32, rows = H // cell, cols = W // cell
  pooled  (N, rows, cols) float32, rows = H // pool, cols = W // pool
  out     (N, rows * cols) float32, the contrast-normalised thumbnails (scratch: the same shape)
"""
import math

from anl_ti.runtime import ti

FLAT_U8 = ti.types.ndarray(dtype=ti.u8, ndim=1)
FLAT_F32 = ti.types.ndarray(dtype=ti.f32, ndim=1)
GREY_WEIGHTS = (0.299, 0.587, 0.114)  # ITU-R BT.601 luma
GREY_SCALE = 1000  # a grey ray caster's pixels: GREY_SCALE x the grey value, exact integers
GREY_PER_MILLE = tuple(round(weight * GREY_SCALE) for weight in GREY_WEIGHTS)  # (299, 587, 114)
UNIT_EPSILON = 1e-12  # torch.nn.functional.normalize's: below this length a row is not scaled up


@ti.func
def grey(frames: ti.template(), base, row, col, width):
    pixel = base + (row * width + col) * 3
    return (GREY_WEIGHTS[0] * ti.cast(frames[pixel], ti.f32) + GREY_WEIGHTS[1] * ti.cast(frames[pixel + 1], ti.f32)
            + GREY_WEIGHTS[2] * ti.cast(frames[pixel + 2], ti.f32))


# atan(z) on [0, 1] as an odd polynomial of degree 11, within 2e-6 rad (a minimax fit): several times
# cheaper than atan2, whose cost led the histograms; the descriptor stays within 1e-4 of atan2's
# (tests/test_perception3d.py).
ATAN_COEFFICIENTS = (0.99997726, -0.33262347, 0.19354346, -0.11643287, 0.05265332, -0.01172120)


@ti.func
def atan_unit(z):
    z2 = z * z
    total = 0.0
    for k in ti.static(range(len(ATAN_COEFFICIENTS) - 1, -1, -1)):
        total = total * z2 + ATAN_COEFFICIENTS[k]
    return z * total


@ti.func
def unsigned_angle(d_row, d_col):
    """The gradient's orientation folded into [0, pi), as atan2(d_row, d_col) mod pi; not both 0."""
    along_row, along_col = ti.abs(d_row), ti.abs(d_col)
    angle = 0.0
    if along_col >= along_row:
        angle = atan_unit(along_row / along_col)
    else:
        angle = 0.5 * math.pi - atan_unit(along_col / along_row)
    if d_row * d_col < 0.0:  # the second quadrant (or the fourth, the same unsigned orientation)
        angle = math.pi - angle
    if angle >= math.pi:
        angle -= math.pi
    return angle


@ti.kernel
def cell_histograms(
    frames: FLAT_U8, cells: FLAT_F32, count: ti.i32, height: ti.i32, width: ti.i32, cell: ti.i32,
    bins: ti.template(),
):
    """The parallel loop runs over (frame, cell): each cell sums its votes in registers and writes once."""
    rows = height // cell
    cols = width // cell
    for n, cell_row, cell_col in ti.ndrange(count, rows, cols):
        base = n * height * width * 3
        votes = ti.Vector([0.0] * bins)
        for d_row_in_cell in range(cell):
            row = cell_row * cell + d_row_in_cell
            for d_col_in_cell in range(cell):
                col = cell_col * cell + d_col_in_cell
                d_row = 0.0
                d_col = 0.0
                if 0 < row < height - 1:
                    d_row = grey(frames, base, row + 1, col, width) - grey(frames, base, row - 1, col, width)
                if 0 < col < width - 1:
                    d_col = grey(frames, base, row, col + 1, width) - grey(frames, base, row, col - 1, width)
                magnitude = ti.sqrt(d_row * d_row + d_col * d_col)
                if magnitude > 0.0:
                    position = unsigned_angle(d_row, d_col) * (bins / math.pi) - 0.5  # bin centres at (k + 0.5) pi / bins
                    for k in ti.static(range(bins)):
                        # The linear split between the two nearest bins, as a tent about each centre (circular).
                        distance = ti.abs(position - k)
                        distance = ti.min(distance, bins - distance)
                        votes[k] += magnitude * ti.max(0.0, 1.0 - distance)
        out = ((n * rows + cell_row) * cols + cell_col) * bins
        for k in ti.static(range(bins)):
            cells[out + k] = votes[k]


@ti.func
def block_means_row(frames: ti.template(), pooled: ti.template(), n, row, height, width, pool, grey: ti.template()):
    """Row `row` of frame n's pool x pool grey block means. Each block sums its red, green and blue
    bytes as integers and weighs them once: a third of the time of weighing every pixel in float.
    `grey` frames (a grey ray caster's, GREY_SCALE x the grey value) sum one integer a pixel."""
    rows = height // pool
    cols = width // pool
    values = ti.static(1 if grey else 3)
    base = n * height * width * values
    for col in range(cols):
        grey_total, red, green, blue = 0, 0, 0, 0  # local sums: += on the output would be an atomic add per pixel
        for d_row in range(pool):
            pixel = base + ((row * pool + d_row) * width + col * pool) * values
            for k in range(pool):
                if ti.static(grey):
                    grey_total += frames[pixel + k]
                else:
                    red += ti.cast(frames[pixel + 3 * k], ti.i32)
                    green += ti.cast(frames[pixel + 3 * k + 1], ti.i32)
                    blue += ti.cast(frames[pixel + 3 * k + 2], ti.i32)
        grey_sum = 0.0
        if ti.static(grey):
            grey_sum = grey_total / GREY_SCALE
        else:
            grey_sum = GREY_WEIGHTS[0] * red + GREY_WEIGHTS[1] * green + GREY_WEIGHTS[2] * blue
        pooled[(n * rows + row) * cols + col] = grey_sum / (pool * pool)


@ti.kernel
def grey_block_means(frames: FLAT_U8, pooled: FLAT_F32, count: ti.i32, height: ti.i32, width: ti.i32, pool: ti.i32):
    """The mean grey value of every pool x pool block of each frame (the blocks that fit); the outer
    loop runs over (frame, block row)."""
    for n, row in ti.ndrange(count, height // pool):
        block_means_row(frames, pooled, n, row, height, width, pool, False)


@ti.func
def window_row_sums(image: ti.template(), sums: ti.template(), base, rows, cols, window, squared: ti.template()):
    """sums[pixel] = the sum of image (or of its square) over the `window` pixels of its row centred on
    it, edges replicated (the neighbours outside are the nearest edge pixel): the first half of a
    separable box filter, as a running sum (one pixel in, one out, per step)."""
    half = window // 2
    for row in range(rows):
        row_start = base + row * cols
        total = 0.0
        for d_col in range(window):
            total += _value(image, row_start + ti.min(ti.max(d_col - half, 0), cols - 1), squared)
        for col in range(cols):
            sums[row_start + col] = total
            total += (_value(image, row_start + ti.min(col + half + 1, cols - 1), squared)
                      - _value(image, row_start + ti.max(col - half, 0), squared))


@ti.func
def _value(image: ti.template(), index, squared: ti.template()):
    value = image[index]
    if ti.static(squared):
        value *= value
    return value


@ti.func
def window_column_start(sums: ti.template(), base, col, rows, cols, window):
    """The sum of `sums` (row sums, window_row_sums) over the `window` rows centred on row 0 of column
    `col`, edges replicated: times 1 / window^2, the window x window mean there."""
    half = window // 2
    total = 0.0
    for d_row in range(window):
        total += sums[base + ti.min(ti.max(d_row - half, 0), rows - 1) * cols + col]
    return total


@ti.func
def window_column_step(sums: ti.template(), base, row, col, rows, cols, window):
    """What that sum gains from being centred on row `row` to being centred on row + 1."""
    half = window // 2
    return (sums[base + ti.min(row + half + 1, rows - 1) * cols + col]
            - sums[base + ti.max(row - half, 0) * cols + col])


@ti.kernel
def contrast_thumbnails(
    frames: ti.types.ndarray(ndim=1), pooled: FLAT_F32, sums: FLAT_F32, centred: FLAT_F32, out: FLAT_F32,
    count: ti.i32, height: ti.i32, width: ti.i32, pool: ti.i32, window: ti.i32, floor: ti.f32, grey: ti.template(),
):
    """Per frame (the parallel loop; RGB uint8, or a grey ray caster's int32 with `grey`): its grey
    block means, each minus their local mean, over the local standard deviation plus `floor`, then
    mean-centred and scaled to unit length (a zero thumbnail stays zero). One launch in place of a dozen torch passes over small images; `sums`
    is scratch of the same shape. The box filters are running sums, along rows and then down
    columns: a few operations per pixel whatever the window."""
    rows = height // pool
    cols = width // pool
    size = rows * cols
    area = ti.cast(window * window, ti.f32)
    for n in range(count):
        base = n * size
        for row in range(rows):
            block_means_row(frames, pooled, n, row, height, width, pool, grey)
        window_row_sums(pooled, sums, base, rows, cols, window, False)
        for col in range(cols):
            total = window_column_start(sums, base, col, rows, cols, window)
            for row in range(rows):
                k = base + row * cols + col
                centred[k] = pooled[k] - total / area
                total += window_column_step(sums, base, row, col, rows, cols, window)
        window_row_sums(centred, sums, base, rows, cols, window, True)
        out_total = 0.0
        for col in range(cols):
            total = window_column_start(sums, base, col, rows, cols, window)
            for row in range(rows):
                k = base + row * cols + col
                # A running sum of squares can fall a rounding error below 0.
                value = centred[k] / (ti.sqrt(ti.max(total / area, 0.0)) + floor)
                out[k] = value
                out_total += value
                total += window_column_step(sums, base, row, col, rows, cols, window)
        mean = out_total / size
        squares = 0.0
        for k in range(size):
            value = out[base + k] - mean
            out[base + k] = value
            squares += value * value
        scale = 1.0 / ti.max(ti.sqrt(squares), UNIT_EPSILON)
        for k in range(size):
            out[base + k] *= scale
