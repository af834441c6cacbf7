"""`anl render office`: the office's top-down plan beside first-person frames at fixed poses, one
column per lighting (lights on and off side by side, or one of them)."""
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from anl_ti.conventions import FREE, LIGHTS, ORIENTATION_STEP, Orientation
from anl_ti.errors import AnlError
from anl_ti.render.sheet import (
    BACKGROUND_BGR, FRAME_SCALE, MAP_SCALE, POSE_BGR, WALL_BGR, check_png_path, label_above, side_by_side, write_png,
)
from anl_ti.runtime import init_taichi
from anl_ti.world.maze_world import stack_worlds
from anl_ti.world.office import DECORATIONS, FURNITURE, PLAN_TOP, office_world
from anl_ti.world.textures import make_texture_bank
from anl_ti.world.views import render_poses, shared_ray_caster
from kernels.raycast import CameraConfig

# Poses in plan coordinates (row, col, orientation): one or two per kind of room.
SHEET_POSES = (
    (18.5, 3.5, Orientation.EAST),  # down the corridor
    (8.5, 6.5, Orientation.NORTH),  # office 1, towards its window
    (13.5, 58.5, Orientation.NORTH),  # the meeting room's table
    (35.5, 5.5, Orientation.EAST),  # the kitchen
    (23.5, 34.5, Orientation.SOUTH),  # the open plan, between desk islands
    (44.5, 66.5, Orientation.WEST),  # the open plan's south aisle
)
FURNITURE_BGR = (60, 110, 160)
WINDOW_BGR = (230, 170, 60)
DECORATION_BGR = (40, 160, 40)
PANEL_BGR = (0, 200, 255)
FLOOR_TINT = 0.5


@dataclass(frozen=True)
class OfficeSheetConfig:
    lights: tuple[str, ...] = LIGHTS  # one column of frames per lighting, in this order


def _draw_plan(world, poses: np.ndarray) -> np.ndarray:
    """The 70 x 70 grid: walls, furniture, windows and posters, ceiling panels, the numbered poses."""
    size = world.occupancy.shape[0] * MAP_SCALE
    images = make_texture_bank(0).images
    mean_bgr = images.reshape(len(images), -1, 3).mean(axis=1)[:, ::-1]  # (N, 3) of every texture
    # Free cells in a pale tint of their floor, so that the rooms read.
    floor_tint = FLOOR_TINT * mean_bgr[world.floor_texture] + (1 - FLOOR_TINT) * np.array(BACKGROUND_BGR)
    picture = np.where(world.occupancy[..., None] == FREE, floor_tint, np.array(WALL_BGR)).astype(np.uint8)
    for piece in FURNITURE:
        rows, cols = piece.area.slices(PLAN_TOP)
        picture[rows, cols] = FURNITURE_BGR
    for decoration in DECORATIONS:
        rows, cols = decoration.area.slices(PLAN_TOP)
        picture[rows, cols] = WINDOW_BGR if decoration.kind == "window" else DECORATION_BGR
    picture = cv2.resize(picture, (size, size), interpolation=cv2.INTER_NEAREST)
    for row, col, *_ in world.lighting.lights:
        cv2.circle(picture, (int(col * MAP_SCALE), int(row * MAP_SCALE)), MAP_SCALE // 2 + 1, PANEL_BGR, -1)
    for number, (row, col, orientation) in enumerate(poses, start=1):
        centre = (int(col * MAP_SCALE), int(row * MAP_SCALE))
        d_row, d_col = ORIENTATION_STEP[int(orientation)]
        tip = (int((col + 2.5 * d_col) * MAP_SCALE), int((row + 2.5 * d_row) * MAP_SCALE))
        cv2.circle(picture, centre, MAP_SCALE, POSE_BGR, -1)
        cv2.arrowedLine(picture, centre, tip, POSE_BGR, 2, tipLength=0.4)
        cv2.putText(picture, str(number), (centre[0] + 6, centre[1] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.45, POSE_BGR, 1)
    return picture


def office_frames(lights: str, poses: np.ndarray) -> np.ndarray:
    """(P, H, W, 3) uint8 RGB frames of the office at grid poses (P, 3) row, col, orientation."""
    init_taichi()
    camera = CameraConfig()
    return shared_ray_caster(0, camera).render(render_poses(poses[:, :2], poses[:, 2]),
                                               stack_worlds([office_world()], lights),
                                               world_index=np.zeros(len(poses), dtype=np.int32))


def render_office_sheet(config: OfficeSheetConfig) -> np.ndarray:
    """The sheet as a BGR uint8 image."""
    if not config.lights or any(lights not in LIGHTS for lights in config.lights):
        raise AnlError(f"lights must be some of {', '.join(LIGHTS)}, got {config.lights}")
    poses = np.array([(row + PLAN_TOP, col, orientation) for row, col, orientation in SHEET_POSES], dtype=np.float64)
    camera = CameraConfig()
    columns = []
    for lights in config.lights:
        tiles = []
        for number, (frame, pose) in enumerate(zip(office_frames(lights, poses), poses), start=1):
            big = cv2.resize(frame[..., ::-1], (camera.width * FRAME_SCALE, camera.height * FRAME_SCALE),
                             interpolation=cv2.INTER_NEAREST)
            tiles.append(label_above(big, f"{number}: lights {lights}, facing {'ENWS'[int(pose[2])]}"))
        columns.append(np.concatenate(tiles, axis=0))
    frame_block = np.concatenate(columns, axis=1)
    world = office_world()
    title = (f"office: 70x50 plan on the 70x70 grid, {len(world.lighting.lights)} ceiling panels, "
             f"{len(world.lights_off.lights)} windows")
    return side_by_side(label_above(_draw_plan(world, poses), title), frame_block)


def write_office_sheet(config: OfficeSheetConfig, path: str | Path) -> dict:
    """Render the sheet and write it as PNG, atomically. Returns what was drawn."""
    check_png_path(path)
    sheet = render_office_sheet(config)
    write_png(sheet, path)
    return {"path": str(path), "width": sheet.shape[1], "height": sheet.shape[0], "lights": list(config.lights),
            "poses": len(SHEET_POSES)}
