"""A plain NumPy ray caster, for tests and `anl bench render` only.

It draws exactly what kernels/raycast.py describes, from first principles and
without its tables: one ray per column walked through the grid with DDA (all
rays of all frames at once, front to back); at every cell each pixel of the
column not yet drawn is classified by broadcasting: ceiling, floor or block top
(where its ray meets them before leaving the cell), or the face of the next
cell (a wall, or a block that rises higher). It is slow and simple on purpose;
the Taichi kernel is checked against it.
"""
import numpy as np

from kernels.raycast import BRIGHTNESS_ONE, LIGHT_MAP_LEVELS, CameraConfig, Scenes, mip_chain, scene_light_maps

F32 = np.float32


def _lighting(scenes: Scenes, maps, map_index, camera: CameraConfig, world, point_row, point_col, point_height):
    """Each pixel's light, arrays of one shape: the ambient level where its world has no point lights,
    else its world's light map, trilinear between the cell corners and height levels around the point."""
    maps = np.asarray(maps, F32)
    rows, cols = maps.shape[1] - 1, maps.shape[2] - 1
    at_row = np.clip(point_row, F32(0), F32(rows)).astype(F32)
    at_col = np.clip(point_col, F32(0), F32(cols)).astype(F32)
    level_step = F32(camera.wall_height / (LIGHT_MAP_LEVELS - 1))
    at_level = np.clip(point_height / level_step, F32(0), F32(LIGHT_MAP_LEVELS - 1)).astype(F32)
    row0 = np.minimum(at_row.astype(np.int64), rows - 1)
    col0 = np.minimum(at_col.astype(np.int64), cols - 1)
    level0 = np.minimum(at_level.astype(np.int64), LIGHT_MAP_LEVELS - 2)
    t_row, t_col, t_level = at_row - row0, at_col - col0, at_level - level0
    m = np.asarray(map_index)[world]
    factor = np.zeros(np.broadcast(at_row, at_col, at_level, m).shape, F32)
    for d_row in (0, 1):
        for d_col in (0, 1):
            for d_level in (0, 1):
                weight = ((t_row if d_row else F32(1) - t_row) * (t_col if d_col else F32(1) - t_col)
                          * (t_level if d_level else F32(1) - t_level))
                factor = factor + weight * maps[m, row0 + d_row, col0 + d_col, level0 + d_level]
    lit = np.asarray(scenes.light_count)[world] > 0
    return np.where(lit, factor, np.asarray(scenes.ambient, F32)[world]).astype(F32)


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
    blocks = np.zeros(occupancy.shape, F32) if scenes.block_height is None else np.asarray(scenes.block_height, F32)
    grid_rows, grid_cols = occupancy.shape[1:]
    focal = F32(camera.focal_length)
    eye, ceiling = F32(camera.eye_height), F32(camera.wall_height)
    texels_per_cell = F32(textures.shape[1] / camera.texture_tile)
    mask = textures.shape[1] - 1
    levels = mip_chain(textures)
    light_map = scene_light_maps(scenes, camera)  # (maps, index of each world's)

    # One ray per (frame, column): dir + u * right, right = dir turned clockwise on screen.
    pos_row = np.repeat(poses[:, 0].astype(F32), width)  # (K = N*W,)
    pos_col = np.repeat(poses[:, 1].astype(F32), width)
    dir_row = np.repeat((-np.sin(poses[:, 2])).astype(F32), width)
    dir_col = np.repeat(np.cos(poses[:, 2]).astype(F32), width)
    u = np.tile(((np.arange(width) + 0.5 - width / 2) / (width / 2) * camera.tan_half_fov).astype(F32), frames)
    ray_row = (dir_row + dir_col * u).astype(F32)
    ray_col = (dir_col - dir_row * u).astype(F32)
    ray_world = np.repeat(world, width)
    rays = len(ray_row)

    # Floor below the horizon, ceiling above: the depth where each row's ray meets the plane.
    offset = (np.arange(height) + 0.5 - height / 2).astype(F32)  # (H,) rows below the horizon
    plane_above_eye = np.where(offset > 0, eye, ceiling - eye)
    row_depth = (focal * plane_above_eye / np.abs(offset)).astype(F32)  # (H,)
    row_level = _mip_level(row_depth, camera, textures.shape[1], len(levels))
    row_shade = (F32(1) / (F32(1) + row_depth / F32(camera.shade_half_distance))).astype(F32)

    def plane_pixels(ray, row, surface_texture, plane_height):
        """Floor or ceiling pixels (rays, rows of the same length): the texture of the point's cell."""
        point_row = pos_row[ray] + row_depth[row] * ray_row[ray]
        point_col = pos_col[ray] + row_depth[row] * ray_col[ray]
        cell = (ray_world[ray], np.clip(point_row.astype(np.int64), 0, grid_rows - 1),
                np.clip(point_col.astype(np.int64), 0, grid_cols - 1))
        rgb = _sample(levels, np.asarray(surface_texture)[cell], row_level[row],
                      (point_row * texels_per_cell).astype(np.int64) & mask,
                      (point_col * texels_per_cell).astype(np.int64) & mask)
        light = _lighting(scenes, *light_map, camera, ray_world[ray], point_row, point_col, np.full(len(ray), plane_height, F32))
        return _shade(rgb, row_shade[row] * light)

    def top_pixels(ray, row, top_height, texture):
        """Pixels of block tops at heights (below the eye): the depth where the row's ray meets the top."""
        depth = (focal * (eye - top_height) / offset[row]).astype(F32)
        point_row = pos_row[ray] + depth * ray_row[ray]
        point_col = pos_col[ray] + depth * ray_col[ray]
        rgb = _sample(levels, texture, _mip_level(depth, camera, textures.shape[1], len(levels)),
                      (point_row * texels_per_cell).astype(np.int64) & mask,
                      (point_col * texels_per_cell).astype(np.int64) & mask)
        shade = (F32(1) / (F32(1) + depth / F32(camera.shade_half_distance))).astype(F32)
        return _shade(rgb, shade * _lighting(scenes, *light_map, camera, ray_world[ray], point_row, point_col, top_height))

    def face_pixels(ray, row, pixel_height, depth, crossed_col, cell_row, cell_col):
        """Pixels of the faces hit at `depth` by each ray, at the heights its rows meet them."""
        hit_row = pos_row[ray] + depth * ray_row[ray]
        hit_col = pos_col[ray] + depth * ray_col[ray]
        # Which face was hit (its outward normal faces the viewer) and where along it.
        face = np.where(crossed_col, np.where(ray_col[ray] > 0, 2, 0), np.where(ray_row[ray] > 0, 1, 3))
        along = np.select([face == 2, face == 0, face == 1],
                          [hit_row, F32(grid_rows) - hit_row, F32(grid_cols) - hit_col], hit_col).astype(F32)
        texture = np.asarray(scenes.face_texture)[ray_world[ray], cell_row, cell_col, face]
        texel_row = ((ceiling - pixel_height) * texels_per_cell).astype(np.int64) & mask
        rgb = _sample(levels, texture, _mip_level(depth, camera, textures.shape[1], len(levels)), texel_row,
                      (along * texels_per_cell).astype(np.int64) & mask)
        face_shade = np.where(crossed_col, F32(1), F32(camera.side_shade))
        shade = (face_shade / (F32(1) + depth / F32(camera.shade_half_distance))).astype(F32)
        return _shade(rgb, shade * _lighting(scenes, *light_map, camera, ray_world[ray], hit_row, hit_col, pixel_height))

    # DDA through the grid, every ray front to back; at each cell a row is drawn by the first surface it
    # meets: the ceiling or the cell's floor (or block top) before the ray leaves the cell, else the face
    # of the next cell if that rises higher. Walls and the grid's edge stop the ray.
    cell_row = np.floor(pos_row).astype(np.int64)
    cell_col = np.floor(pos_col).astype(np.int64)
    with np.errstate(divide="ignore"):
        delta_row = np.where(ray_row != 0, np.abs(F32(1) / ray_row), F32(1e30)).astype(F32)
        delta_col = np.where(ray_col != 0, np.abs(F32(1) / ray_col), F32(1e30)).astype(F32)
    step_row = np.where(ray_row > 0, 1, -1)
    step_col = np.where(ray_col > 0, 1, -1)
    row_line, col_line = cell_row.astype(F32), cell_col.astype(F32)
    side_row = np.where(ray_row > 0, row_line + F32(1) - pos_row, pos_row - row_line) * delta_row
    side_col = np.where(ray_col > 0, col_line + F32(1) - pos_col, pos_col - col_line) * delta_col
    surface = np.zeros(rays, F32)  # the current cell's floor or block-top height
    surface_cell = (cell_row.copy(), cell_col.copy())
    done = np.zeros((rays, height), dtype=bool)
    pixels = np.zeros((rays, height, 3), dtype=np.uint8)
    walking = np.ones(rays, dtype=bool)
    while walking.any():
        index = np.nonzero(walking)[0]
        crossed_col = side_col[index] < side_row[index]
        at_col, at_row = index[crossed_col], index[~crossed_col]
        side_col[at_col] += delta_col[at_col]
        cell_col[at_col] += step_col[at_col]
        side_row[at_row] += delta_row[at_row]
        cell_row[at_row] += step_row[at_row]
        depth = np.where(crossed_col, side_col[index] - delta_col[index], side_row[index] - delta_row[index]).astype(F32)
        pixel_height = eye - offset[None, :] * (depth / focal)[:, None]  # (I, H)
        open_rows = ~done[index]
        current = surface[index]

        ceiling_rows = open_rows & (pixel_height >= ceiling)
        ray, row = np.nonzero(ceiling_rows)
        pixels[index[ray], row] = plane_pixels(index[ray], row, scenes.ceiling_texture, ceiling)
        open_rows &= ~ceiling_rows

        below = open_rows & (pixel_height < current[:, None]) & (current < eye)[:, None]
        ray, row = np.nonzero(below & (current == 0)[:, None])
        pixels[index[ray], row] = plane_pixels(index[ray], row, scenes.floor_texture, F32(0))
        ray, row = np.nonzero(below & (current > 0)[:, None])
        top_texture = np.asarray(scenes.floor_texture)[ray_world[index[ray]], surface_cell[0][index[ray]],
                                                       surface_cell[1][index[ray]]]
        pixels[index[ray], row] = top_pixels(index[ray], row, current[ray], top_texture)
        open_rows &= ~below

        rows_now, cols_now = cell_row[index], cell_col[index]
        outside = (rows_now < 0) | (rows_now >= grid_rows) | (cols_now < 0) | (cols_now >= grid_cols)
        clipped_row, clipped_col = np.clip(rows_now, 0, grid_rows - 1), np.clip(cols_now, 0, grid_cols - 1)
        occupied = occupancy[ray_world[index], clipped_row, clipped_col] != 0
        block = blocks[ray_world[index], clipped_row, clipped_col]
        next_height = np.where(outside | (occupied & (block <= 0)), ceiling,
                               np.where(occupied, np.minimum(block, ceiling), F32(0))).astype(F32)
        face_rows = open_rows & (next_height > current)[:, None] & (pixel_height < next_height[:, None])
        ray, row = np.nonzero(face_rows)
        pixels[index[ray], row] = face_pixels(index[ray], row, pixel_height[ray, row], depth[ray], crossed_col[ray],
                                              clipped_row[ray], clipped_col[ray])
        open_rows &= ~face_rows

        done[index] = ~open_rows
        surface[index] = next_height
        surface_cell[0][index], surface_cell[1][index] = rows_now, cols_now
        walking[index] = ~(outside | (next_height >= ceiling) | ~open_rows.any(axis=1))
    return pixels.reshape(frames, width, height, 3).transpose(0, 2, 1, 3).copy()
