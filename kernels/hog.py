"""Histograms of oriented gradients per cell, for B frames in one launch (anl_ti/perception/hog.py),
and the grey block means of the `render` perception's thumbnails (anl_ti/perception/render.py).

For each frame (the outer, parallel loop) every pixel's grey value gradient
([-1, 0, 1] in each direction, 0 on the frame's border rows or columns) votes
its magnitude into the two unsigned orientation bins nearest its angle, split
linearly, of the cell the pixel is in. Arrays are flat:
  frames  (N, H, W, 3) uint8 RGB
  cells   (N, rows, cols, bins) float32, rows = H // cell, cols = W // cell
  pooled  (N, rows, cols) float32, rows = H // pool, cols = W // pool
"""
import math

from anl_ti.runtime import ti

FLAT_U8 = ti.types.ndarray(dtype=ti.u8, ndim=1)
FLAT_F32 = ti.types.ndarray(dtype=ti.f32, ndim=1)
GREY_WEIGHTS = (0.299, 0.587, 0.114)  # ITU-R BT.601 luma


@ti.func
def grey(frames: ti.template(), base, row, col, width):
    pixel = base + (row * width + col) * 3
    return (GREY_WEIGHTS[0] * ti.cast(frames[pixel], ti.f32) + GREY_WEIGHTS[1] * ti.cast(frames[pixel + 1], ti.f32)
            + GREY_WEIGHTS[2] * ti.cast(frames[pixel + 2], ti.f32))


@ti.kernel
def cell_histograms(
    frames: FLAT_U8, cells: FLAT_F32, count: ti.i32, height: ti.i32, width: ti.i32, cell: ti.i32, bins: ti.i32,
):
    rows = height // cell
    cols = width // cell
    for n in range(count):
        out = n * rows * cols * bins
        for k in range(rows * cols * bins):
            cells[out + k] = 0.0
        base = n * height * width * 3
        for row in range(rows * cell):
            for col in range(cols * cell):
                d_row = 0.0
                d_col = 0.0
                if 0 < row < height - 1:
                    d_row = grey(frames, base, row + 1, col, width) - grey(frames, base, row - 1, col, width)
                if 0 < col < width - 1:
                    d_col = grey(frames, base, row, col + 1, width) - grey(frames, base, row, col - 1, width)
                magnitude = ti.sqrt(d_row * d_row + d_col * d_col)
                if magnitude > 0.0:
                    angle = ti.atan2(d_row, d_col)
                    if angle < 0.0:
                        angle += math.pi
                    if angle >= math.pi:  # atan2 of a zero row gradient with a negative column one
                        angle -= math.pi
                    position = angle * (bins / math.pi) - 0.5  # bin centres at (k + 0.5) pi / bins
                    lower = ti.floor(position)
                    upper_share = position - lower
                    lower_bin = (ti.cast(lower, ti.i32) + bins) % bins
                    upper_bin = (lower_bin + 1) % bins
                    target = out + ((row // cell) * cols + col // cell) * bins
                    cells[target + lower_bin] += magnitude * (1.0 - upper_share)
                    cells[target + upper_bin] += magnitude * upper_share


@ti.kernel
def grey_block_means(frames: FLAT_U8, pooled: FLAT_F32, count: ti.i32, height: ti.i32, width: ti.i32, pool: ti.i32):
    """The mean grey value of every pool x pool block of each frame (the blocks that fit).

    Each block sums its red, green and blue bytes as integers and weighs them once: a third
    of the time of weighing every pixel in float. The outer loop runs over (frame, block row)."""
    rows = height // pool
    cols = width // pool
    for n, row in ti.ndrange(count, rows):
        base = n * height * width * 3
        for col in range(cols):
            red, green, blue = 0, 0, 0  # local sums: += on the output would be an atomic add per pixel
            for d_row in range(pool):
                pixel = base + ((row * pool + d_row) * width + col * pool) * 3
                for k in range(pool):
                    red += ti.cast(frames[pixel + 3 * k], ti.i32)
                    green += ti.cast(frames[pixel + 3 * k + 1], ti.i32)
                    blue += ti.cast(frames[pixel + 3 * k + 2], ti.i32)
            grey_sum = GREY_WEIGHTS[0] * red + GREY_WEIGHTS[1] * green + GREY_WEIGHTS[2] * blue
            pooled[(n * rows + row) * cols + col] = grey_sum / (pool * pool)
