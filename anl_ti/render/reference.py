"""A plain NumPy ray caster, for tests and `anl bench render` only.

It draws exactly what kernels/raycast.py describes, from first principles and
without its tables: one ray per column walked through the grid with DDA (all
rays of all frames at once), then every pixel classified as wall, floor or
ceiling by broadcasting. It is slow and simple on purpose; the Taichi kernel is
checked against it.
"""
import numpy as np

from kernels.raycast import (
    BRIGHTNESS_ONE, LIGHT_COL, LIGHT_HEIGHT, LIGHT_INTENSITY, LIGHT_RADIUS, LIGHT_ROW, CameraConfig, Scenes, mip_chain,
)

F32 = np.float32


def _cast_rays(occupancy, world, pos_row, pos_col, ray_row, ray_col):
    """DDA for rays (K,): depth of the first wall, the wall cell, whether a column line was crossed."""
    rows, cols = occupancy.shape[1:]
    cell_row = np.floor(pos_row).astype(np.int64)
    cell_col = np.floor(pos_col).astype(np.int64)
    with np.errstate(divide="ignore"):
        delta_row = np.where(ray_row != 0, np.abs(F32(1) / ray_row), F32(1e30)).astype(F32)
        delta_col = np.where(ray_col != 0, np.abs(F32(1) / ray_col), F32(1e30)).astype(F32)
    step_row = np.where(ray_row > 0, 1, -1)
    step_col = np.where(ray_col > 0, 1, -1)
    # Distance along the ray to the first row line and the first column line.
    row_line, col_line = cell_row.astype(F32), cell_col.astype(F32)
    side_row = np.where(ray_row > 0, row_line + F32(1) - pos_row, pos_row - row_line) * delta_row
    side_col = np.where(ray_col > 0, col_line + F32(1) - pos_col, pos_col - col_line) * delta_col
    crossed_col = np.ones(len(pos_row), dtype=bool)
    walking = np.ones(len(pos_row), dtype=bool)
    while walking.any():
        index = np.nonzero(walking)[0]
        col_first = side_col[index] < side_row[index]
        crossed_col[index] = col_first
        at_col, at_row = index[col_first], index[~col_first]
        side_col[at_col] += delta_col[at_col]
        cell_col[at_col] += step_col[at_col]
        side_row[at_row] += delta_row[at_row]
        cell_row[at_row] += step_row[at_row]
        outside = (cell_row[index] < 0) | (cell_row[index] >= rows) | (cell_col[index] < 0) | (cell_col[index] >= cols)
        inside = ~outside
        hit = outside.copy()
        hit[inside] = occupancy[world[index[inside]], cell_row[index[inside]], cell_col[index[inside]]] != 0
        walking[index[hit]] = False
    depth = np.where(crossed_col, side_col - delta_col, side_row - delta_row).astype(F32)
    return depth, np.clip(cell_row, 0, rows - 1), np.clip(cell_col, 0, cols - 1), crossed_col


def _lighting(scenes: Scenes, world, point_row, point_col, point_height):
    """Ambient plus the point lights of each pixel's world: arrays of one shape."""
    factor = np.asarray(scenes.ambient, dtype=F32)[world].astype(F32)
    lights = np.asarray(scenes.lights, dtype=F32)
    count = np.asarray(scenes.light_count)
    for light in range(lights.shape[1]):
        row, col, height, intensity, radius = (
            lights[world, light, k] for k in (LIGHT_ROW, LIGHT_COL, LIGHT_HEIGHT, LIGHT_INTENSITY, LIGHT_RADIUS)
        )
        in_use = light < count[world]
        radius = np.where(in_use, radius, F32(1))  # unused slots may hold zeros
        squared = (point_row - row) ** 2 + (point_col - col) ** 2 + (point_height - height) ** 2
        contribution = intensity / (F32(1) + squared / (radius * radius))
        factor = factor + np.where(in_use, contribution, F32(0)).astype(F32)
    return factor


def _mip_level(depth, camera: CameraConfig, texture_size: int, levels: int):
    """The finest mip level whose texel is at least one pixel: floor(log2(texels per pixel))."""
    texels_per_pixel = depth * np.float64(texture_size / camera.texture_tile) / camera.focal_length
    return np.clip(np.floor(np.log2(np.maximum(texels_per_pixel, 1.0))), 0, levels - 1).astype(np.int64)


def _sample(levels, texture, level, texel_row, texel_col):
    """Texels (..., 3) at full-resolution coordinates, each read at its own mip level."""
    texel_row, texel_col, texture, level = np.broadcast_arrays(texel_row, texel_col, texture, level)
    rgb = np.zeros(texture.shape + (3,), dtype=np.uint8)
    for k, mip in enumerate(levels):
        at = level == k
        rgb[at] = mip[texture[at], texel_row[at] >> k, texel_col[at] >> k]
    return rgb


def _shade(texel_rgb, brightness):
    """(..., 3) uint8 texels times brightness, in the kernel's fixed point."""
    scale = (brightness * F32(BRIGHTNESS_ONE) + F32(0.5)).astype(np.int64)
    value = (texel_rgb.astype(np.int64) * scale[..., None] + BRIGHTNESS_ONE // 2) // BRIGHTNESS_ONE
    return np.minimum(value, 255).astype(np.uint8)


def render_reference(textures: np.ndarray, camera: CameraConfig, poses, scenes: Scenes, world_index=None) -> np.ndarray:
    """(N, H, W, 3) uint8 frames for poses (N, 3) row, col, angle; same meaning as RayCaster.render."""
    poses = np.asarray(poses, dtype=np.float64)
    frames, height, width = len(poses), camera.height, camera.width
    world = np.arange(frames) if world_index is None else np.asarray(world_index, dtype=np.int64)
    occupancy = np.asarray(scenes.occupancy)
    grid_rows, grid_cols = occupancy.shape[1:]
    focal = F32(camera.focal_length)
    texels_per_cell = F32(textures.shape[1] / camera.texture_tile)
    mask = textures.shape[1] - 1
    levels = mip_chain(textures)

    # One ray per (frame, column): dir + u * right, right = dir turned clockwise on screen.
    pos_row = np.repeat(poses[:, 0].astype(F32), width)  # (N*W,)
    pos_col = np.repeat(poses[:, 1].astype(F32), width)
    dir_row = np.repeat((-np.sin(poses[:, 2])).astype(F32), width)
    dir_col = np.repeat(np.cos(poses[:, 2]).astype(F32), width)
    u = np.tile(((np.arange(width) + 0.5 - width / 2) / (width / 2) * camera.tan_half_fov).astype(F32), frames)
    ray_row = (dir_row + dir_col * u).astype(F32)
    ray_col = (dir_col - dir_row * u).astype(F32)
    ray_world = np.repeat(world, width)
    depth, cell_row, cell_col, crossed_col = _cast_rays(occupancy, ray_world, pos_row, pos_col, ray_row, ray_col)
    hit_row = pos_row + depth * ray_row
    hit_col = pos_col + depth * ray_col

    # Which face was hit (its outward normal faces the viewer) and where along it.
    face = np.where(crossed_col, np.where(ray_col > 0, 2, 0), np.where(ray_row > 0, 1, 3))
    along = np.select(
        [face == 2, face == 0, face == 1], [hit_row, F32(grid_rows) - hit_row, F32(grid_cols) - hit_col], hit_col
    ).astype(F32)
    wall_texture = np.asarray(scenes.face_texture)[ray_world, cell_row, cell_col, face]
    texel_col = (along * texels_per_cell).astype(np.int64) & mask
    face_shade = np.where(crossed_col, F32(1), F32(camera.side_shade))
    wall_shade = (face_shade / (F32(1) + depth / F32(camera.shade_half_distance))).astype(F32)

    # Every pixel: the height where its ray meets the wall plane of its column.
    offset = (np.arange(height) + 0.5 - height / 2).astype(F32)  # (H,) rows below the horizon
    wall_height = F32(camera.wall_height)
    pixel_height = F32(camera.eye_height) - offset[None, :] * (depth / focal)[:, None]  # (N*W, H)
    on_wall = (pixel_height >= 0) & (pixel_height < wall_height)
    texel_row = ((wall_height - pixel_height) * texels_per_cell).astype(np.int64) & mask
    wall_level = _mip_level(depth, camera, textures.shape[1], len(levels))
    wall_rgb = _sample(levels, wall_texture[:, None], wall_level[:, None], texel_row, texel_col[:, None])  # (N*W, H, 3)
    wall_light = _lighting(scenes, ray_world[:, None], hit_row[:, None], hit_col[:, None], pixel_height)
    wall_pixels = _shade(wall_rgb, wall_shade[:, None] * wall_light)

    # Floor below the horizon, ceiling above: the depth where the row's ray meets the plane.
    on_floor = offset > 0
    plane_above_eye = np.where(on_floor, F32(camera.eye_height), wall_height - F32(camera.eye_height))
    row_depth = (focal * plane_above_eye / np.abs(offset)).astype(F32)  # (H,)
    point_row = pos_row[:, None] + row_depth[None, :] * ray_row[:, None]  # (N*W, H)
    point_col = pos_col[:, None] + row_depth[None, :] * ray_col[:, None]
    # Wall pixels get a point too (beyond their wall, maybe off the grid); it is not used.
    point_cell_row = np.clip(point_row.astype(np.int64), 0, grid_rows - 1)
    point_cell_col = np.clip(point_col.astype(np.int64), 0, grid_cols - 1)
    point_cell = ray_world[:, None], point_cell_row, point_cell_col
    surface = np.where(on_floor[None, :], np.asarray(scenes.floor_texture)[point_cell],
                       np.asarray(scenes.ceiling_texture)[point_cell])
    row_level = _mip_level(row_depth, camera, textures.shape[1], len(levels))
    surface_rgb = _sample(levels, surface, row_level[None, :], (point_row * texels_per_cell).astype(np.int64) & mask,
                          (point_col * texels_per_cell).astype(np.int64) & mask)
    point_height = np.where(on_floor, F32(0), wall_height)[None, :]
    surface_light = _lighting(scenes, ray_world[:, None], point_row, point_col, point_height)
    row_shade = (F32(1) / (F32(1) + row_depth / F32(camera.shade_half_distance))).astype(F32)
    surface_pixels = _shade(surface_rgb, row_shade[None, :] * surface_light)

    pixels = np.where(on_wall[..., None], wall_pixels, surface_pixels)  # (N*W, H, 3)
    return pixels.reshape(frames, width, height, 3).transpose(0, 2, 1, 3).copy()
