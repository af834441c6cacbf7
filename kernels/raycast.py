"""First-person ray casting on occupancy grids: one launch renders N frames from N poses.

Geometry, in grid-cell units (a cell is about 40 cm): cell (r, c) covers rows
[r, r+1) and columns [c, c+1); a pose is (row, col, angle) with the angle in
radians, 0 facing east (+col) and pi/2 facing north (-row). Walls fill whole
cells, are `wall_height` tall and meet a flat ceiling at that height; the eye
is `eye_height` above the floor. Column x looks along dir + u * right with
u = (x + 0.5 - W/2) / (W/2) * tan(fov/2), so the depth of a hit is its
distance along the view direction (no fisheye).

Blocks (furniture) fill whole cells too but may be lower than the walls: an
occupied cell with a positive `block_height` is a box of that height, with a
top face (its cell's floor texture). Each column walks the grid front to back,
as Doom draws sectors of different heights: the rows not yet drawn are always
one run [top, bottom) (ceiling rows finish from the top; floor, block-top and
face rows from the bottom, since a pixel's height at a given depth falls down
the column). In each cell, the rows whose ray reaches the ceiling, or sinks
below the cell's floor or block top, before leaving the cell are drawn; then,
if the next cell rises higher (a block, a wall, the grid's edge), the rows that
meet its face. The walk ends at a wall or when no row is left, so casting goes
on past blocks lower than the eye and over taller ones. On worlds without
blocks this draws exactly the frames of a single wall hit per column.

Textures repeat every `texture_tile` cells, anchored to the world, so they do
not swim when the agent moves; a wall column's depth is constant, so its
texture row is affine in the screen row (exactly perspective correct), and
floor and ceiling points come from a per-row depth table. Textures are
mip-mapped (2x2 box filter per level) so that distant walls and floors do not
sparkle: a wall column, or a floor or ceiling row, reads the coarsest level
whose texels are still no larger than one pixel's footprint at its depth
(depth / focal). Brightness is texel * distance shade * face shade * lighting,
applied in fixed point (BRIGHTNESS_ONE); lighting is the world's ambient level
plus its point lights, each adding intensity / (1 + distance^2 / radius^2)
without shadows (Maze3D has none): lights on and off are a property of the
scene arrays, not of this kernel. A world without point lights is lit by its
ambient level alone; one with point lights reads its light map (`light_maps`):
ambient plus lights sampled at every cell corner at LIGHT_MAP_LEVELS heights
from floor to ceiling, interpolated trilinearly, as lightmaps do, so a pixel
costs the same whatever the number of lights (the office's 17 panels: within
1 grey level of the exact sum on 99 % of pixels, 0.2 on average). A face's
column has one (row, col), so it reads the map once per height level and each
of its pixels only interpolates between levels.

Per world (index w), the scene arrays are
  occupancy        (Bw, R, C)    uint8, nonzero = wall
  face_texture     (Bw, R, C, 4) int32, texture of each face by its outward
                                 normal: 0 east, 1 north, 2 west, 3 south
  floor_texture    (Bw, R, C)    int32
  ceiling_texture  (Bw, R, C)    int32
  ambient          (Bw,)         float32
  lights           (Bw, L, 5)    float32, rows of LIGHT_FIELDS
  light_count      (Bw,)         int32, lights in use
  light_map        (U, R+1, C+1, LIGHT_MAP_LEVELS) float32 (None: made from
                                 the lights when rendering), light_map_index
                                 (Bw,) int32 the map of each world
  block_height     (Bw, R, C)    float32, height of the block on an occupied
                                 cell, 0 (or the array None) for a full wall
"""
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from anl_ti.runtime import ti
from kernels.hog import GREY_PER_MILLE

LIGHT_FIELDS = ("row", "col", "height", "intensity", "radius")
LIGHT_ROW, LIGHT_COL, LIGHT_HEIGHT, LIGHT_INTENSITY, LIGHT_RADIUS = (LIGHT_FIELDS.index(name) for name in LIGHT_FIELDS)
CHANNELS = 3

# Face index by DDA outcome: a ray that crossed a column line moving +col hits
# the west face of the next cell, and so on (orientation indices).
FACE_EAST, FACE_NORTH, FACE_WEST, FACE_SOUTH = 0, 1, 2, 3
# The ray distance between grid-line crossings of a ray component that is zero: it never crosses one.
NO_CROSSING = 1e30
# Brightness is applied in fixed point: this integer stands for 1.0.
BRIGHTNESS_ONE = 256
# Light is sampled at every cell corner at this many heights, floor to ceiling, and interpolated.
LIGHT_MAP_LEVELS = 4


@dataclass(frozen=True)
class CameraConfig:
    """Frame size and the fixed geometry of every scene, in grid cells."""

    height: int = 60
    width: int = 108
    horizontal_fov_degrees: float = 90.0
    eye_height: float = 3.0  # 1.2 m
    wall_height: float = 6.0  # 2.4 m, also the ceiling
    texture_tile: float = 2.0  # one texture repeat per 80 cm
    shade_half_distance: float = 24.0  # brightness halves at this depth
    side_shade: float = 0.8  # north and south faces, so that corners read

    @property
    def tan_half_fov(self) -> float:
        return math.tan(math.radians(self.horizontal_fov_degrees) / 2)

    @property
    def focal_length(self) -> float:
        """Pixels per unit of height at unit depth."""
        return (self.width / 2) / self.tan_half_fov


class Scenes(NamedTuple):
    """The renderer's per-world arrays (see the module docstring); NumPy or torch."""

    occupancy: object
    face_texture: object
    floor_texture: object
    ceiling_texture: object
    ambient: object
    lights: object
    light_count: object
    block_height: object = None  # None: every occupied cell is a full-height wall
    light_map: object = None  # (U, R + 1, C + 1, LIGHT_MAP_LEVELS); None: made from the lights at render time
    light_map_index: object = None  # (Bw,) the light map of each world


def mip_chain(textures: np.ndarray) -> list[np.ndarray]:
    """(N, T, T, 3) uint8 -> levels (N, T >> k, T >> k, 3), each the rounded 2x2 mean of the one before."""
    levels = [textures]
    while levels[-1].shape[1] > 1:
        previous = levels[-1].astype(np.uint32)
        count, size = previous.shape[:2]
        blocks = previous.reshape(count, size // 2, 2, size // 2, 2, CHANNELS).sum(axis=(2, 4))
        levels.append(((blocks + 2) // 4).astype(np.uint8))
    return levels


def level_depths(camera: CameraConfig, texture_size: int, levels: int) -> np.ndarray:
    """(levels,) float32: depth from which each mip level is used (2^k texels per pixel)."""
    texels_per_cell = texture_size / camera.texture_tile
    return (2.0 ** np.arange(levels) * camera.focal_length / texels_per_cell).astype(np.float32)


def pack_textures(textures: np.ndarray) -> np.ndarray:
    """(N, T, T, 3) uint8 -> (N, S) uint32: every mip level flattened after the one before,
    R in the low byte, so that a texel is one load."""
    flat = []
    for level in mip_chain(textures):
        rgb = level.astype(np.uint32).reshape(len(textures), -1, CHANNELS)
        flat.append(rgb[..., 0] | (rgb[..., 1] << 8) | (rgb[..., 2] << 16))
    return np.concatenate(flat, axis=1)


@ti.func
def dda_start(pos_row, pos_col, ray_row, ray_col):
    """The grid walk (DDA) of a ray from (pos_row, pos_col) along (ray_row, ray_col), before its first
    crossing: its cell, the cell step along each axis, the ray distance between crossings of each
    axis's grid lines, and the distance to its first crossing of each (depth along the view direction
    where the ray is dir + plane * right)."""
    cell_row = ti.cast(ti.floor(pos_row), ti.i32)
    cell_col = ti.cast(ti.floor(pos_col), ti.i32)
    delta_row = NO_CROSSING
    delta_col = NO_CROSSING
    if ray_row != 0.0:
        delta_row = ti.abs(1.0 / ray_row)
    if ray_col != 0.0:
        delta_col = ti.abs(1.0 / ray_col)
    step_row = 1 if ray_row > 0 else -1
    step_col = 1 if ray_col > 0 else -1
    side_row = (cell_row + 1.0 - pos_row) * delta_row if ray_row > 0 else (pos_row - cell_row) * delta_row
    side_col = (cell_col + 1.0 - pos_col) * delta_col if ray_col > 0 else (pos_col - cell_col) * delta_col
    return cell_row, cell_col, step_row, step_col, delta_row, delta_col, side_row, side_col


@ti.data_oriented
class RayCaster:
    """Owns the texture bank on the Taichi side and the per-row and per-column tables."""

    def __init__(self, textures: np.ndarray, camera: CameraConfig = CameraConfig(), grey: bool = False):
        count, size, size_x, channels = textures.shape
        if size != size_x or channels != CHANNELS or size & (size - 1):
            raise ValueError(f"textures must be (N, T, T, 3) with T a power of two, got {textures.shape}")
        self.camera = camera
        # grey: each pixel one int32, 1000 x its BT.601 grey value (kernels/hog.py GREY_PER_MILLE), exactly
        # what the RGB pixel's bytes give: thumbnails read one value a pixel instead of three.
        self.grey = grey
        self.pixel_values = 1 if grey else CHANNELS
        self.texture_size = size
        self.size_bits = size.bit_length() - 1
        self.levels = self.size_bits + 1
        packed = pack_textures(textures)
        self.textures = ti.field(ti.u32, shape=packed.shape)  # (N, all levels' texels)
        self.textures.from_numpy(packed)
        level_sizes = size >> np.arange(self.levels)
        self.level_offset = ti.field(ti.i32, shape=self.levels)  # first texel of each level
        self.level_offset.from_numpy(np.concatenate([[0], np.cumsum(level_sizes**2)[:-1]]).astype(np.int32))
        self.level_depth = ti.field(ti.f32, shape=self.levels)
        self.level_depth.from_numpy(level_depths(camera, size, self.levels))
        self.row_offset = ti.field(ti.f32, shape=camera.height)  # screen rows below the horizon
        self.row_depth = ti.field(ti.f32, shape=camera.height)  # depth of the floor or ceiling seen there
        self.row_shade = ti.field(ti.f32, shape=camera.height)  # distance shade at that depth
        self.row_level = ti.field(ti.i32, shape=camera.height)  # mip level at that depth
        rows = row_offsets(camera)
        depth = row_depths(camera)
        self.row_offset.from_numpy(rows)
        self.row_depth.from_numpy(depth)
        self.row_shade.from_numpy(distance_shade(depth, camera))
        self.row_level.from_numpy(mip_level(depth, level_depths(camera, size, self.levels)))
        self.column_plane = ti.field(ti.f32, shape=camera.width)  # right-vector factor per column
        self.column_plane.from_numpy(column_planes(camera))

    def render(self, poses, scenes: Scenes, world_index=None, out=None):
        """Frames (N, H, W, 3) uint8 for poses (N, 3) (row, col, angle in radians); a `grey` caster's
        are (N, H, W) int32, 1000 x the grey value of the same pixels.

        `world_index` (N,) says which world each frame is in (default: frame n in
        world n). `out`, a C-contiguous NumPy array or torch tensor, is written in
        place and returned; without it a NumPy array is allocated.
        """
        views = pose_views(poses)  # (N, 4)
        count = views.shape[0]
        expected = (count, self.camera.height, self.camera.width) + (() if self.grey else (CHANNELS,))
        if world_index is None:
            world_index = np.arange(count, dtype=np.int32)
        world_index = _as_array(world_index, np.int32)
        worlds = scenes.occupancy.shape[0]
        in_range = count == 0 or 0 <= int(world_index.min()) <= int(world_index.max()) < worlds
        if tuple(world_index.shape) != (count,) or not in_range:
            raise ValueError(f"world_index must be ({count},) with values in 0..{worlds - 1}")
        dtype = np.int32 if self.grey else np.uint8
        if out is None:
            out = np.empty(expected, dtype=dtype)
        if tuple(out.shape) != expected:
            raise ValueError(f"out has shape {tuple(out.shape)}, expected {expected}")
        if count == 0:
            return out
        self._render(
            views,
            world_index,
            _as_array(scenes.occupancy, np.uint8),
            _block_heights(scenes),
            _as_array(scenes.face_texture, np.int32),
            _as_array(scenes.floor_texture, np.int32),
            _as_array(scenes.ceiling_texture, np.int32),
            _as_array(scenes.ambient, np.float32),
            _as_array(scenes.light_count, np.int32),
            *scene_light_maps(scenes, self.camera),
            _flat_view(out, dtype),
        )
        return out

    @ti.func
    def _write_pixel(self, frames: ti.template(), pixel, texel, scale):
        """Texel times a fixed-point brightness (BRIGHTNESS_ONE = 1), rounded, clamped, stored (grey: the
        three bytes weighed per mille, summed)."""
        grey = 0
        for channel in ti.static(range(CHANNELS)):
            value = ti.min((((texel >> (8 * channel)) & 0xFF) * scale + BRIGHTNESS_ONE // 2) // BRIGHTNESS_ONE, 255)
            if ti.static(self.grey):
                grey += GREY_PER_MILLE[channel] * ti.cast(value, ti.i32)
            else:
                frames[pixel + channel] = ti.cast(value, ti.u8)
        if ti.static(self.grey):
            frames[pixel] = grey

    @ti.func
    def _mip_level(self, depth):
        level = 0
        for k in ti.static(range(1, self.levels)):
            level += ti.cast(depth >= self.level_depth[k], ti.i32)
        return level

    @ti.func
    def _texel(self, texture, level, texel_row, texel_col):
        """Full-resolution texel coordinates, read at a mip level."""
        level_bits = self.size_bits - level
        index = self.level_offset[level] + ((texel_row >> level) << level_bits) + (texel_col >> level)
        return self.textures[texture, index]

    @ti.func
    def _level_step(self):
        return ti.static(self.camera.wall_height / (LIGHT_MAP_LEVELS - 1))

    @ti.func
    def _lighting(self, w, point_row, point_col, point_height, light_map: ti.template(),
                  light_map_index: ti.template()):
        """World w's light at a point: its light map, trilinear between cell corners and height levels."""
        rows = light_map.shape[1] - 1
        cols = light_map.shape[2] - 1
        level_step = ti.static(self.camera.wall_height / (LIGHT_MAP_LEVELS - 1))
        at_row = ti.min(ti.max(point_row, 0.0), ti.cast(rows, ti.f32))
        at_col = ti.min(ti.max(point_col, 0.0), ti.cast(cols, ti.f32))
        at_level = ti.min(ti.max(point_height / level_step, 0.0), LIGHT_MAP_LEVELS - 1.0)
        row0 = ti.min(ti.cast(at_row, ti.i32), rows - 1)
        col0 = ti.min(ti.cast(at_col, ti.i32), cols - 1)
        level0 = ti.min(ti.cast(at_level, ti.i32), LIGHT_MAP_LEVELS - 2)
        t_row = at_row - row0
        t_col = at_col - col0
        t_level = at_level - level0
        m = light_map_index[w]
        factor = 0.0
        for corner in ti.static(range(8)):
            d_row, d_col, d_level = ti.static(corner >> 2, (corner >> 1) & 1, corner & 1)
            weight = (t_row if d_row else 1.0 - t_row) * (t_col if d_col else 1.0 - t_col) * (
                t_level if d_level else 1.0 - t_level)
            factor += weight * light_map[m, row0 + d_row, col0 + d_col, level0 + d_level]
        return factor

    @ti.kernel
    def _render(
        self,
        views: ti.types.ndarray(dtype=ti.f32, ndim=2),  # (N, 4) row, col, dir_row, dir_col
        world_index: ti.types.ndarray(dtype=ti.i32, ndim=1),  # (N,)
        occupancy: ti.types.ndarray(dtype=ti.u8, ndim=3),  # (Bw, R, C)
        block_height: ti.types.ndarray(dtype=ti.f32, ndim=3),  # (Bw, R, C)
        face_texture: ti.types.ndarray(dtype=ti.i32, ndim=4),  # (Bw, R, C, 4)
        floor_texture: ti.types.ndarray(dtype=ti.i32, ndim=3),  # (Bw, R, C)
        ceiling_texture: ti.types.ndarray(dtype=ti.i32, ndim=3),  # (Bw, R, C)
        ambient: ti.types.ndarray(dtype=ti.f32, ndim=1),  # (Bw,)
        light_count: ti.types.ndarray(dtype=ti.i32, ndim=1),  # (Bw,)
        light_map: ti.types.ndarray(dtype=ti.f32, ndim=4),  # (U, R + 1, C + 1, LIGHT_MAP_LEVELS)
        light_map_index: ti.types.ndarray(dtype=ti.i32, ndim=1),  # (Bw,)
        frames: ti.types.ndarray(ndim=1),  # (N * H * W * 3,) uint8 or (grey) (N * H * W,) int32, a flat view
    ):
        texels_per_cell = ti.static(self.texture_size / self.camera.texture_tile)
        texel_mask = ti.static(self.texture_size - 1)
        eye = ti.static(self.camera.eye_height)
        ceiling = ti.static(self.camera.wall_height)
        row_stride = ti.static(self.camera.width * self.pixel_values)
        grid_rows = occupancy.shape[1]
        grid_cols = occupancy.shape[2]
        max_steps = grid_rows + grid_cols  # a ray leaves the grid after at most this many crossings
        for n, x in ti.ndrange(views.shape[0], self.camera.width):
            w = world_index[n]
            pos_row = views[n, 0]
            pos_col = views[n, 1]
            dir_row = views[n, 2]
            dir_col = views[n, 3]
            plane = self.column_plane[x]
            # right = dir turned clockwise on screen: east -> south, north -> east.
            ray_row = dir_row + dir_col * plane
            ray_col = dir_col - dir_row * plane
            has_lights = light_count[w] > 0
            world_ambient = ambient[w]
            column = (n * self.camera.height * self.camera.width + x) * self.pixel_values  # pixel (n, 0, x)

            # DDA over the grid, front to back. The rows not yet drawn are one run [top, bottom):
            # ceiling rows finish from the top, floor, block-top and face rows from the bottom.
            cell_row, cell_col, step_row, step_col, delta_row, delta_col, side_row, side_col = dda_start(
                pos_row, pos_col, ray_row, ray_col)
            top = 0
            bottom = self.camera.height
            surface = 0.0  # height of the current cell's floor or block top
            surface_row = cell_row
            surface_col = cell_col
            for _ in range(max_steps):
                crossed_col_line = side_col < side_row
                if crossed_col_line:
                    side_col += delta_col
                    cell_col += step_col
                else:
                    side_row += delta_row
                    cell_row += step_row
                depth = side_col - delta_col if crossed_col_line else side_row - delta_row  # where the cell is left
                height_per_row = depth / self.camera.focal_length  # world height spanned by one screen row
                # Ceiling rows: the ray has risen to the ceiling before leaving the cell.
                while top < bottom and eye - self.row_offset[top] * height_per_row >= ceiling:
                    self._surface_pixel(frames, column + top * row_stride, top, w, pos_row, pos_col, ray_row,
                                        ray_col, ceiling_texture, ceiling, world_ambient, has_lights, light_map,
                                        light_map_index)
                    top += 1
                # Floor or block-top rows: the ray has sunk below the cell's surface before leaving it
                # (a block as tall as the eye or taller shows no top).
                while surface < eye and bottom > top and eye - self.row_offset[bottom - 1] * height_per_row < surface:
                    y = bottom - 1
                    if surface == 0.0:
                        self._surface_pixel(frames, column + y * row_stride, y, w, pos_row, pos_col, ray_row, ray_col,
                                            floor_texture, 0.0, world_ambient, has_lights, light_map,
                                            light_map_index)
                    else:
                        self._top_pixel(frames, column + y * row_stride, y, w, pos_row, pos_col, ray_row, ray_col,
                                        surface, floor_texture[w, surface_row, surface_col], world_ambient,
                                        has_lights, light_map, light_map_index)
                    bottom -= 1
                outside = cell_row < 0 or cell_row >= grid_rows or cell_col < 0 or cell_col >= grid_cols
                next_height = ceiling  # the grid's edge and wall cells are full height
                if not outside:
                    next_height = 0.0
                    if occupancy[w, cell_row, cell_col] != 0:
                        next_height = ceiling
                        if block_height[w, cell_row, cell_col] > 0.0:
                            next_height = ti.min(block_height[w, cell_row, cell_col], ceiling)
                if next_height > surface:  # the face of the next cell rises above this one's surface
                    bottom = self._face_rows(frames, column, top, bottom, w, pos_row, pos_col, ray_row, ray_col, depth,
                                             crossed_col_line, step_row, step_col,
                                             ti.min(ti.max(cell_row, 0), grid_rows - 1),
                                             ti.min(ti.max(cell_col, 0), grid_cols - 1), next_height, face_texture,
                                             world_ambient, has_lights, light_map, light_map_index)
                surface = next_height
                surface_row = cell_row
                surface_col = cell_col
                if outside or next_height >= ceiling or top >= bottom:
                    break

    @ti.func
    def _face_rows(
        self, frames: ti.template(), column, top, bottom, w, pos_row, pos_col, ray_row, ray_col, depth,
        crossed_col_line, step_row, step_col, cell_row, cell_col, face_height, face_texture: ti.template(),
        world_ambient, has_lights, light_map: ti.template(), light_map_index: ti.template(),
    ):
        """Draw the rows of [top, bottom) that meet the face of (cell_row, cell_col) at `depth` below
        `face_height` (a run ending at `bottom`); returns the new bottom, the first row drawn."""
        texels_per_cell = ti.static(self.texture_size / self.camera.texture_tile)
        texel_mask = ti.static(self.texture_size - 1)
        grid_rows = face_texture.shape[1]
        grid_cols = face_texture.shape[2]
        hit_row = pos_row + depth * ray_row
        hit_col = pos_col + depth * ray_col
        # The face hit and the texture coordinate along it, increasing to the
        # viewer's right (offset by the grid size to stay non-negative).
        face = FACE_WEST if step_col > 0 else FACE_EAST
        along = hit_row if step_col > 0 else grid_rows - hit_row
        face_shade = 1.0
        if not crossed_col_line:
            face = FACE_NORTH if step_row > 0 else FACE_SOUTH
            along = grid_cols - hit_col if step_row > 0 else hit_col
            face_shade = self.camera.side_shade
        wall_texture = face_texture[w, cell_row, cell_col, face]
        wall_level = self._mip_level(depth)
        texel_col = ti.cast(along * texels_per_cell, ti.i32) & texel_mask
        wall_shade = face_shade / (1.0 + depth / self.camera.shade_half_distance)
        wall_scale = ti.cast(wall_shade * world_ambient * BRIGHTNESS_ONE + 0.5, ti.u32)
        height_per_row = depth / self.camera.focal_length
        # The face's column has one (row, col): its light at each height level once, then per pixel
        # only the interpolation between levels (the same trilinear value, in another order).
        column_light = ti.Vector([0.0] * LIGHT_MAP_LEVELS)
        if has_lights:
            for level in ti.static(range(LIGHT_MAP_LEVELS)):
                column_light[level] = self._lighting(w, hit_row, hit_col, level * self._level_step(), light_map,
                                                     light_map_index)
        y = bottom - 1
        while y >= top:
            height = self.camera.eye_height - self.row_offset[y] * height_per_row
            if height >= face_height:
                break
            texel_row = ti.cast((self.camera.wall_height - height) * texels_per_cell, ti.i32) & texel_mask
            texel = self._texel(wall_texture, wall_level, texel_row, texel_col)
            scale = wall_scale
            if has_lights:
                at_level = ti.min(ti.max(height / self._level_step(), 0.0), LIGHT_MAP_LEVELS - 1.0)
                light = 0.0
                for level in ti.static(range(LIGHT_MAP_LEVELS)):
                    light += ti.max(0.0, 1.0 - ti.abs(at_level - level)) * column_light[level]
                scale = ti.cast(wall_shade * light * BRIGHTNESS_ONE + 0.5, ti.u32)
            self._write_pixel(frames, column + y * self.camera.width * self.pixel_values, texel, scale)
            y -= 1
        return y + 1

    @ti.func
    def _top_pixel(
        self, frames: ti.template(), pixel, y, w, pos_row, pos_col, ray_row, ray_col, surface_height, texture,
        world_ambient, has_lights, light_map: ti.template(), light_map_index: ti.template(),
    ):
        """One pixel of a block's top face (below the eye): the point the row's ray meets it."""
        texels_per_cell = ti.static(self.texture_size / self.camera.texture_tile)
        texel_mask = ti.static(self.texture_size - 1)
        depth = self.camera.focal_length * (self.camera.eye_height - surface_height) / self.row_offset[y]
        point_row = pos_row + depth * ray_row
        point_col = pos_col + depth * ray_col
        texel = self._texel(texture, self._mip_level(depth), ti.cast(point_row * texels_per_cell, ti.i32) & texel_mask,
                            ti.cast(point_col * texels_per_cell, ti.i32) & texel_mask)
        light = world_ambient
        if has_lights:
            light = self._lighting(w, point_row, point_col, surface_height, light_map, light_map_index)
        shade = 1.0 / (1.0 + depth / self.camera.shade_half_distance)
        self._write_pixel(frames, pixel, texel, ti.cast(shade * light * BRIGHTNESS_ONE + 0.5, ti.u32))

    @ti.func
    def _surface_pixel(
        self, frames: ti.template(), pixel, y, w, pos_row, pos_col, ray_row, ray_col,
        surface_texture: ti.template(), surface_height, world_ambient, has_lights,
        light_map: ti.template(), light_map_index: ti.template(),
    ):
        """One floor or ceiling pixel: the point the row's ray meets the plane, its cell's texture."""
        texels_per_cell = ti.static(self.texture_size / self.camera.texture_tile)
        texel_mask = ti.static(self.texture_size - 1)
        row_depth = self.row_depth[y]
        point_row = pos_row + row_depth * ray_row
        point_col = pos_col + row_depth * ray_col
        # The point is nearer than the column's wall, so inside the grid; min() guards rounding.
        cell_row = ti.min(ti.cast(point_row, ti.i32), surface_texture.shape[1] - 1)
        cell_col = ti.min(ti.cast(point_col, ti.i32), surface_texture.shape[2] - 1)
        texel = self._texel(
            surface_texture[w, cell_row, cell_col],
            self.row_level[y],
            ti.cast(point_row * texels_per_cell, ti.i32) & texel_mask,
            ti.cast(point_col * texels_per_cell, ti.i32) & texel_mask,
        )
        light = world_ambient
        if has_lights:
            light = self._lighting(w, point_row, point_col, surface_height, light_map, light_map_index)
        self._write_pixel(frames, pixel, texel, ti.cast(self.row_shade[y] * light * BRIGHTNESS_ONE + 0.5, ti.u32))


def row_offsets(camera: CameraConfig) -> np.ndarray:
    """(H,) float32 screen rows below the horizon at each row's centre."""
    return (np.arange(camera.height, dtype=np.float64) + 0.5 - camera.height / 2).astype(np.float32)


def row_depths(camera: CameraConfig) -> np.ndarray:
    """(H,) float32 depth of the floor (rows below the horizon) or the ceiling (above) seen at each row."""
    rows = np.arange(camera.height, dtype=np.float64) + 0.5 - camera.height / 2
    above_or_below_eye = np.where(rows > 0, camera.eye_height, camera.wall_height - camera.eye_height)
    return (camera.focal_length * above_or_below_eye / np.abs(rows)).astype(np.float32)


def column_planes(camera: CameraConfig) -> np.ndarray:
    """(W,) float32 factor of the right vector in each column's ray."""
    columns = (np.arange(camera.width, dtype=np.float64) + 0.5 - camera.width / 2) / (camera.width / 2)
    return (columns * camera.tan_half_fov).astype(np.float32)


def distance_shade(depth, camera: CameraConfig):
    """Brightness factor at a depth: 1 at the eye, 1/2 at `shade_half_distance`."""
    return (1.0 / (1.0 + depth / np.float32(camera.shade_half_distance))).astype(np.float32)


def mip_level(depth, level_depth: np.ndarray):
    """Mip level at each depth: how many level thresholds after the first it has passed."""
    depth = np.asarray(depth, dtype=np.float32)
    return (depth[..., None] >= level_depth[1:]).sum(axis=-1).astype(np.int32)


def pose_views(poses) -> np.ndarray:
    """(N, 3) row, col, angle -> (N, 4) float32 row, col, dir_row, dir_col (north is -row)."""
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise ValueError(f"poses must be (N, 3) row, col, angle, got {poses.shape}")
    angle = poses[:, 2]
    return np.stack([poses[:, 0], poses[:, 1], -np.sin(angle), np.cos(angle)], axis=1).astype(np.float32)


def _flat_view(out, dtype):
    """A 1-D view of `out`, a NumPy array or torch tensor of `dtype`, that shares its memory (never a copy)."""
    name = np.dtype(dtype).name
    if isinstance(out, np.ndarray):
        if out.dtype != dtype or not out.flags.c_contiguous:
            raise ValueError(f"out must be a C-contiguous {name} array")
        return out.reshape(-1)
    if str(out.dtype).removeprefix("torch.") != name:
        raise ValueError(f"out must be a {name} tensor, got {out.dtype}")
    return out.view(-1)  # torch raises if the tensor is not contiguous


def light_maps(ambient, lights, light_count, grid_shape: tuple[int, int], camera: CameraConfig) -> np.ndarray:
    """(Bw, R + 1, C + 1, LIGHT_MAP_LEVELS) float32: each world's ambient plus its point lights
    (intensity / (1 + d^2 / radius^2)) at every cell corner and height level (0 to the wall height)."""
    ambient, lights, light_count = np.asarray(ambient, np.float32), np.asarray(lights, np.float32), np.asarray(light_count)
    rows = np.arange(grid_shape[0] + 1, dtype=np.float32)[:, None, None]
    cols = np.arange(grid_shape[1] + 1, dtype=np.float32)[None, :, None]
    heights = np.linspace(0, camera.wall_height, LIGHT_MAP_LEVELS, dtype=np.float32)[None, None, :]
    maps = np.empty((len(ambient), len(rows), cols.shape[1], LIGHT_MAP_LEVELS), dtype=np.float32)
    for world in range(len(ambient)):
        maps[world] = ambient[world]
        for row, col, height, intensity, radius in lights[world, : light_count[world]]:
            squared = (rows - row) ** 2 + (cols - col) ** 2 + (heights - height) ** 2
            maps[world] += intensity / (np.float32(1) + squared / (radius * radius))
    return maps


def scene_light_maps(scenes: Scenes, camera: CameraConfig) -> tuple:
    """(light map, light map index) of the scenes, made from their lights where they bring none."""
    if scenes.light_map is not None:
        return _as_array(scenes.light_map, np.float32), _as_array(scenes.light_map_index, np.int32)
    worlds = scenes.occupancy.shape[0]
    if not np.asarray(scenes.light_count).any():  # ambient only: the kernel reads no map
        return np.zeros((1, 2, 2, LIGHT_MAP_LEVELS), np.float32), np.zeros(worlds, np.int32)
    maps = light_maps(scenes.ambient, scenes.lights, scenes.light_count, tuple(scenes.occupancy.shape[1:]), camera)
    return maps, np.arange(worlds, dtype=np.int32)


def _block_heights(scenes: Scenes):
    """(Bw, R, C) float32 block heights; zeros (every occupied cell a wall) where the scenes give none."""
    if scenes.block_height is None:
        return np.zeros(tuple(scenes.occupancy.shape), dtype=np.float32)
    return _as_array(scenes.block_height, np.float32)


def _as_array(value, dtype):
    """NumPy arrays are made contiguous of `dtype` (no copy when they already are); torch passes as is."""
    if isinstance(value, np.ndarray):
        return np.ascontiguousarray(value, dtype=dtype)
    return value.contiguous()
