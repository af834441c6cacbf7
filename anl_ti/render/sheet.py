"""`anl render maze3d`: a sheet with the top-down map and first-person frames at a few poses."""
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from anl_ti.conventions import FREE, NUM_ORIENTATIONS, ORIENTATION_STEP
from anl_ti.envs.maze3d import Maze3D, Maze3DConfig, random_start
from anl_ti.errors import AnlError
from anl_ti.fileio import atomic_write
from anl_ti.runtime import init_taichi
from anl_ti.world.maze_world import landmark_grid_cells
from anl_ti.world.views import render_poses

MAP_SCALE = 6  # sheet pixels per grid cell
FRAME_SCALE = 2  # sheet pixels per frame pixel
FRAME_COLUMNS = 2
PADDING = 8
LABEL_HEIGHT = 16
WALL_BGR = (60, 60, 60)
FREE_BGR = (235, 235, 235)
POSE_BGR = (0, 0, 220)
TEXT_BGR = (20, 20, 20)
BACKGROUND_BGR = (255, 255, 255)
MAX_VIEW_DISTANCE = 10  # cells between a landmark face and the pose that looks at it


@dataclass(frozen=True)
class SheetConfig:
    seed: int = 0
    landmarks: int = 10
    textures: str = "seen"
    random_poses: int = 4  # plus up to two poses that look at landmarks


def _free_run(world, row: float, col: float, orientation: int, limit: int) -> int:
    """Free cells straight ahead of (row, col) along an orientation, at most `limit`."""
    d_row, d_col = ORIENTATION_STEP[orientation]
    run = 0
    while run < limit and world.occupancy[int(row + (run + 1) * d_row), int(col + (run + 1) * d_col)] == FREE:
        run += 1
    return run


def _longest_view(world, row: float, col: float) -> int:
    """The orientation that sees farthest from a position, so the frame shows the maze."""
    limit = world.occupancy.shape[0]
    return max(range(NUM_ORIENTATIONS), key=lambda o: _free_run(world, row, col, o, limit))


def _cells_in_front(world, face_row: float, face_col: float, face: int, limit: int) -> int:
    """Free cells in a line out from a point on a wall face along its normal, at most `limit`."""
    d_row, d_col = ORIENTATION_STEP[face]
    run = 0
    while run < limit and world.occupancy[math.floor(face_row + (run + 0.5) * d_row),
                                          math.floor(face_col + (run + 0.5) * d_col)] == FREE:
        run += 1
    return run


def _landmark_poses(env: Maze3D, count: int) -> list[tuple[float, float, int]]:
    """Poses facing the first landmarks from as far back as the corridor allows (up to MAX_VIEW_DISTANCE),
    at the centre of the farthest free cell."""
    world = env.worlds[0]
    poses = []
    for landmark in world.landmarks[:count]:
        rows, cols = landmark_grid_cells(landmark, env.config.world)
        d_row, d_col = ORIENTATION_STEP[landmark.face]  # the face's normal points to the viewer
        # The middle of the face, on its edge, then back along its normal into the corridor.
        face_row = (rows.start + rows.stop) / 2 + d_row * 0.5
        face_col = (cols.start + cols.stop) / 2 + d_col * 0.5
        distance = _cells_in_front(world, face_row, face_col, landmark.face, MAX_VIEW_DISTANCE)
        poses.append((face_row + d_row * (distance - 0.5), face_col + d_col * (distance - 0.5),
                      (landmark.face + 2) % NUM_ORIENTATIONS))
    return poses


def _draw_map(env: Maze3D, poses: np.ndarray) -> np.ndarray:
    world = env.worlds[0]
    size = world.occupancy.shape[0] * MAP_SCALE
    picture = np.where(world.occupancy[..., None] == FREE, FREE_BGR, WALL_BGR).astype(np.uint8)
    picture = cv2.resize(picture, (size, size), interpolation=cv2.INTER_NEAREST)
    for landmark in world.landmarks:
        rows, cols = landmark_grid_cells(landmark, env.config.world)
        colour = env.bank.images[landmark.texture].reshape(-1, 3).mean(axis=0)[::-1]
        d_row, d_col = ORIENTATION_STEP[landmark.face]
        # A strip on the free side of the face, in the texture's mean colour, outlined.
        top = (rows.start + max(d_row, 0) * (rows.stop - rows.start)) * MAP_SCALE
        left = (cols.start + max(d_col, 0) * (cols.stop - cols.start)) * MAP_SCALE
        height = (rows.stop - rows.start) * MAP_SCALE if d_row == 0 else MAP_SCALE
        width = (cols.stop - cols.start) * MAP_SCALE if d_col == 0 else MAP_SCALE
        if d_row < 0:
            top -= MAP_SCALE
        if d_col < 0:
            left -= MAP_SCALE
        cv2.rectangle(picture, (left, top), (left + width - 1, top + height - 1), tuple(int(c) for c in colour), -1)
        cv2.rectangle(picture, (left, top), (left + width - 1, top + height - 1), (0, 0, 0), 1)
    for number, (row, col, orientation) in enumerate(poses, start=1):
        centre = (int(col * MAP_SCALE), int(row * MAP_SCALE))
        d_row, d_col = ORIENTATION_STEP[int(orientation)]
        tip = (int((col + 2.5 * d_col) * MAP_SCALE), int((row + 2.5 * d_row) * MAP_SCALE))
        cv2.circle(picture, centre, MAP_SCALE, POSE_BGR, -1)
        cv2.arrowedLine(picture, centre, tip, POSE_BGR, 2, tipLength=0.4)
        cv2.putText(picture, str(number), (centre[0] + 6, centre[1] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.45, POSE_BGR, 1)
    return picture


def label_above(picture: np.ndarray, text: str) -> np.ndarray:
    band = np.full((LABEL_HEIGHT, picture.shape[1], 3), BACKGROUND_BGR, dtype=np.uint8)
    cv2.putText(band, text, (2, LABEL_HEIGHT - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, TEXT_BGR, 1)
    return np.concatenate([band, picture], axis=0)


def pad_to(picture: np.ndarray, height: int, width: int) -> np.ndarray:
    canvas = np.full((height, width, 3), BACKGROUND_BGR, dtype=np.uint8)
    canvas[: picture.shape[0], : picture.shape[1]] = picture
    return canvas


def render_sheet(config: SheetConfig) -> np.ndarray:
    """The sheet as a BGR uint8 image."""
    init_taichi()
    env = Maze3D(Maze3DConfig(landmarks=config.landmarks, textures=config.textures), batch_size=1)
    env.reset(seed=config.seed)
    poses = [(*env.positions[0], env.orientations[0])]
    rng = np.random.default_rng(config.seed)
    while len(poses) < config.random_poses:
        position, _ = random_start(env.worlds[0], env.config.agent_radius, rng)
        poses.append((*position, _longest_view(env.worlds[0], *position)))
    poses += _landmark_poses(env, FRAME_COLUMNS)
    poses = np.array(poses, dtype=np.float64)  # (P, 3) row, col, orientation
    frames = env.renderer.render(render_poses(poses[:, :2], poses[:, 2]), env.scenes,
                                 world_index=np.zeros(len(poses), dtype=np.int32))
    camera = env.config.camera
    tiles = []
    for number, (frame, pose) in enumerate(zip(frames, poses), start=1):
        big = cv2.resize(frame[..., ::-1], (camera.width * FRAME_SCALE, camera.height * FRAME_SCALE),
                         interpolation=cv2.INTER_NEAREST)
        tiles.append(label_above(big, f"{number}: row {pose[0]:.1f} col {pose[1]:.1f} facing {'ENWS'[int(pose[2])]}"))
    tile_height, tile_width = tiles[0].shape[:2]
    while len(tiles) % FRAME_COLUMNS:
        tiles.append(np.full_like(tiles[0], 255))
    rows = [np.concatenate(tiles[k : k + FRAME_COLUMNS], axis=1) for k in range(0, len(tiles), FRAME_COLUMNS)]
    frame_block = np.concatenate(rows, axis=0)
    grid = env.worlds[0].occupancy.shape[0]
    design = env.config.world.design_size
    title = (f"maze3d seed {config.seed}, {config.landmarks} landmarks ({config.textures}), "
             f"{design}x{design} design, {grid}x{grid} grid")
    world = env.worlds[0]
    surfaces = ", ".join(f"{surface}: {env.bank.families[texture].split('/')[1]}" for surface, texture in
                         (("wall", world.wall_texture), ("floor", world.floor_texture[0, 0]),
                          ("ceiling", world.ceiling_texture[0, 0])))
    map_block = label_above(label_above(_draw_map(env, poses), surfaces), title)
    return side_by_side(map_block, frame_block)


def side_by_side(map_block: np.ndarray, frame_block: np.ndarray) -> np.ndarray:
    """The map block left of the frame block, top-aligned, PADDING apart on the background."""
    height = max(map_block.shape[0], frame_block.shape[0])
    return np.concatenate(
        [pad_to(map_block, height, map_block.shape[1]), np.full((height, PADDING, 3), BACKGROUND_BGR, np.uint8),
         pad_to(frame_block, height, frame_block.shape[1])], axis=1)


def check_png_path(path: str | Path) -> None:
    """Before any rendering: a sheet is written as PNG."""
    if Path(path).suffix.lower() != ".png":
        raise AnlError(f"{path}: the sheet is written as PNG; give a .png file name")


def write_png(sheet: np.ndarray, path: str | Path) -> None:
    """A BGR sheet as PNG, atomically."""
    ok, encoded = cv2.imencode(".png", sheet)
    if not ok:
        raise AnlError(f"{path}: PNG encoding failed")
    atomic_write(path, lambda f: f.write(encoded.tobytes()))


def write_sheet(config: SheetConfig, path: str | Path) -> dict:
    """Render the sheet and write it as PNG, atomically. Returns what was drawn."""
    check_png_path(path)
    sheet = render_sheet(config)
    write_png(sheet, path)
    return {"path": str(path), "width": sheet.shape[1], "height": sheet.shape[0], **config.__dict__}
