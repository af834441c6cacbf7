"""The depth-scan network's input: every frame strip's profile down its rows, in one pass (anl_ti/models/depth_scan.py).

A frame's W columns are cut into `rays` strips of W / rays columns. For each row of each strip
the kernel writes five values: the mean R, G, B of the strip's pixels in the row (each mapped
from 0..255 to [-1, 1]), the mean absolute grey difference across (pixel j to j + 1; the frame's
last column repeats the one before it) and down (row r to r + 1; the last row repeats the one
before it), grey being the BT.601 weighted sum of the mapped R, G, B. The outer, parallel loop
is over (frame, strip, row). Arrays are flat:
  frames    (N, H, W, 3) uint8 RGB
  profiles  (N, rays, 5, H) float32
"""
from anl_ti.runtime import ti

FLAT_U8 = ti.types.ndarray(dtype=ti.u8, ndim=1)
FLAT_F32 = ti.types.ndarray(dtype=ti.f32, ndim=1)
PROFILE_FEATURES = 5  # mean R, G, B; mean |grey difference| across and down


@ti.func
def _mapped_grey(frames: ti.template(), pixel, scale: ti.f32, w_r: ti.f32, w_g: ti.f32, w_b: ti.f32):
    return (w_r * (ti.cast(frames[pixel], ti.f32) * scale - 1.0) + w_g * (ti.cast(frames[pixel + 1], ti.f32) * scale - 1.0)
            + w_b * (ti.cast(frames[pixel + 2], ti.f32) * scale - 1.0))


@ti.kernel
def strip_profiles(frames: FLAT_U8, profiles: FLAT_F32, count: ti.i32, height: ti.i32, width: ti.i32, rays: ti.i32,
                   scale: ti.f32, w_r: ti.f32, w_g: ti.f32, w_b: ti.f32):
    strip = width // rays
    for item in range(count * rays * height):
        row = item % height
        k = (item // height) % rays
        n = item // (height * rays)
        below = row + 1 if row < height - 1 else row  # the last row repeats the difference above it
        above = below - 1
        base = n * height * width * 3
        red = 0.0
        green = 0.0
        blue = 0.0
        across = 0.0
        down = 0.0
        for i in range(strip):
            col = k * strip + i
            pixel = base + (row * width + col) * 3
            red += ti.cast(frames[pixel], ti.f32) * scale - 1.0
            green += ti.cast(frames[pixel + 1], ti.f32) * scale - 1.0
            blue += ti.cast(frames[pixel + 2], ti.f32) * scale - 1.0
            left = col if col < width - 1 else col - 1  # the last column repeats the difference before it
            across += ti.abs(_mapped_grey(frames, base + (row * width + left + 1) * 3, scale, w_r, w_g, w_b)
                             - _mapped_grey(frames, base + (row * width + left) * 3, scale, w_r, w_g, w_b))
            down += ti.abs(_mapped_grey(frames, base + (below * width + col) * 3, scale, w_r, w_g, w_b)
                           - _mapped_grey(frames, base + (above * width + col) * 3, scale, w_r, w_g, w_b))
        out = ((n * rays + k) * PROFILE_FEATURES) * height + row
        inverse = 1.0 / strip
        profiles[out] = red * inverse
        profiles[out + height] = green * inverse
        profiles[out + 2 * height] = blue * inverse
        profiles[out + 3 * height] = across * inverse
        profiles[out + 4 * height] = down * inverse
