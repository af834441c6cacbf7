"""Drawing one step of an episode (a `StepRecord`) as an RGB frame, and frames as a contact sheet.

A frame is a row of panels over a line of text (the paper's Figure 4, one row):
the observation (Maze2D: the depth as a bar; Maze3D: the first-person frame), the
likelihood, the belief before the observation (the prediction after the action)
and after it, and the map with the true pose (black) and the belief's argmax
(ringed in its orientation's colour). Likelihood and beliefs are four maps, one
per orientation in its colour (east red, north green, west blue, south yellow:
`ORIENTATION_RGB`), laid out as `ORIENTATION_BLOCK`; a cell is white without mass
and takes its orientation's full colour at the panel's peak (darker = more mass,
`shade`); walls of the map design are grey. `FrameLayout` says where every panel
is, so that a test can read the colour of any cell.
"""
from dataclasses import dataclass

import cv2
import numpy as np

from anl_ti.conventions import FREE, NUM_ORIENTATIONS, ORIENTATION_STEP, Action

# RGB at full mass, per orientation: east red, north green, west blue, south yellow.
ORIENTATION_RGB = np.array([(200, 0, 0), (0, 140, 0), (0, 0, 210), (210, 170, 0)], dtype=np.float64)
EMPTY_RGB = np.array((255, 255, 255), dtype=np.float64)  # a free cell without mass
WALL_RGB = (120, 120, 120)
MAP_FREE_RGB = (240, 240, 240)
TRUE_POSE_RGB = (0, 0, 0)
BACKGROUND_RGB = (255, 255, 255)
TEXT_RGB = (20, 20, 20)
BAR_RGB = (60, 60, 60)
# (block row, block column) of each orientation's map in a panel: east, north on top; west, south below.
ORIENTATION_BLOCK = ((0, 0), (0, 1), (1, 0), (1, 1))
PANEL_TARGET_PX = 72  # the side of one orientation map, about; cells are at least MIN_CELL_PX
MIN_CELL_PX = 2
GAP_PX = 3  # between the orientation maps of a panel, and between panels
LABEL_PX = 14  # the band above each panel for its name
TEXT_PX = 16  # the line of text below the panels
FONT = cv2.FONT_HERSHEY_SIMPLEX
FONT_SCALE = 0.38
POSE_ARROW_CELLS = 0.9  # the true pose's arrow, in cells from its centre
SHEET_COLUMNS = 2
SHEET_GAP_PX = 6
PANELS = ("observation", "likelihood", "before", "after", "map")
PANEL_TITLES = {"observation": "observation", "likelihood": "likelihood", "before": "belief before",
                "after": "belief after", "map": "map, true pose, argmax"}
ACTION_NAMES = {int(action): action.name for action in Action}


@dataclass(frozen=True)
class StepRecord:
    """One step of one episode: what was observed and believed (step 0 is the reset, no action)."""

    step: int
    action: int | None  # the action that led here
    observation: np.ndarray  # Maze2D: () depth; Maze3D: (60, 108, 3) uint8 RGB frame
    likelihood: np.ndarray  # (4, H, W) float32
    belief_before: np.ndarray  # (4, H, W) the prediction: the last belief moved by the action (step 0: the prior)
    belief_after: np.ndarray  # (4, H, W) corrected by the observation
    design: np.ndarray  # (H, W) uint8, 1 = wall
    true_state: np.ndarray  # (3,) int64 row, col, orientation

    @property
    def max_belief(self) -> float:
        return float(self.belief_after.max())

    @property
    def argmax(self) -> tuple[int, int, int]:
        """(row, col, orientation) of the belief's largest mass (the first of equal maxima)."""
        orientation, row, col = np.unravel_index(int(self.belief_after.argmax()), self.belief_after.shape)
        return int(row), int(col), int(orientation)

    @property
    def entropy(self) -> float:
        """The belief's entropy in nats."""
        mass = self.belief_after[self.belief_after > 0].astype(np.float64)
        return max(0.0, float(-(mass * np.log(mass)).sum()))  # never -0.0


@dataclass(frozen=True)
class Rect:
    top: int
    left: int
    height: int
    width: int


@dataclass(frozen=True)
class FrameLayout:
    """Where everything of a frame is, for an H x W grid."""

    height: int
    width: int
    cell_px: int  # one cell of an orientation map
    panels: dict  # name -> Rect of the panel's drawing (below its label)
    frame_height: int
    frame_width: int

    @staticmethod
    def for_grid(height: int, width: int, observation_shape: tuple) -> "FrameLayout":
        cell = max(MIN_CELL_PX, PANEL_TARGET_PX // max(height, width))
        block_height, block_width = 2 * height * cell + GAP_PX, 2 * width * cell + GAP_PX
        if len(observation_shape) == 3:  # a frame: as tall as a panel, its own aspect
            observation_width = round(block_height * observation_shape[1] / observation_shape[0])
        else:
            observation_width = block_width
        widths = {"observation": observation_width, "likelihood": block_width, "before": block_width,
                  "after": block_width, "map": block_width}
        panels, left = {}, GAP_PX
        for name in PANELS:
            panels[name] = Rect(LABEL_PX, left, block_height, widths[name])
            left += widths[name] + GAP_PX
        return FrameLayout(height, width, cell, panels, LABEL_PX + block_height + TEXT_PX, left)

    def orientation_cell(self, panel: str, orientation: int, row: int, col: int) -> tuple[int, int]:
        """The frame pixel (y, x) at the centre of a cell of one orientation's map in a belief panel."""
        rect = self.panels[panel]
        block_row, block_col = ORIENTATION_BLOCK[orientation]
        y = rect.top + block_row * (self.height * self.cell_px + GAP_PX) + row * self.cell_px + self.cell_px // 2
        x = rect.left + block_col * (self.width * self.cell_px + GAP_PX) + col * self.cell_px + self.cell_px // 2
        return y, x

    @property
    def map_cell_px(self) -> int:
        return (2 * self.height * self.cell_px + GAP_PX) // self.height


def shade(fraction: np.ndarray, orientation: int) -> np.ndarray:
    """(..., 3) uint8 RGB of mass fractions of a panel's peak in [0, 1]: white at 0, the orientation's colour at 1."""
    fraction = np.clip(np.asarray(fraction, dtype=np.float64), 0.0, 1.0)[..., None]
    return np.rint(EMPTY_RGB + fraction * (ORIENTATION_RGB[orientation] - EMPTY_RGB)).astype(np.uint8)


def _orientation_maps(values: np.ndarray, design: np.ndarray, layout: FrameLayout) -> np.ndarray:
    """(4, H, W) values -> the panel: four maps in their colours, walls grey."""
    peak = float(values.max())
    fractions = values / peak if peak > 0 else np.zeros_like(values)
    rect = layout.panels["likelihood"]
    panel = np.full((rect.height, rect.width, 3), BACKGROUND_RGB, dtype=np.uint8)
    cell = layout.cell_px
    height, width = design.shape
    for orientation in range(NUM_ORIENTATIONS):
        picture = shade(fractions[orientation], orientation)  # (H, W, 3)
        picture[design != FREE] = WALL_RGB
        picture = np.repeat(np.repeat(picture, cell, axis=0), cell, axis=1)
        block_row, block_col = ORIENTATION_BLOCK[orientation]
        top, left = block_row * (height * cell + GAP_PX), block_col * (width * cell + GAP_PX)
        panel[top: top + height * cell, left: left + width * cell] = picture
    return panel


def _observation_panel(observation: np.ndarray, size: int, rect: Rect) -> np.ndarray:
    panel = np.full((rect.height, rect.width, 3), BACKGROUND_RGB, dtype=np.uint8)
    if observation.ndim == 3:  # a first-person frame
        return cv2.resize(observation, (rect.width, rect.height), interpolation=cv2.INTER_NEAREST)
    depth = int(observation)
    bar_height = rect.height // 4
    top = (rect.height - bar_height) // 2
    length = round(rect.width * min(depth, size) / size)
    cv2.rectangle(panel, (0, top), (rect.width - 1, top + bar_height), WALL_RGB, 1)
    panel[top: top + bar_height + 1, :length] = BAR_RGB
    cv2.putText(panel, f"depth {depth}", (2, top - 4), FONT, FONT_SCALE, TEXT_RGB, 1, cv2.LINE_AA)
    return panel


def _map_panel(record: StepRecord, layout: FrameLayout) -> np.ndarray:
    rect = layout.panels["map"]
    cell = layout.map_cell_px
    panel = np.full((rect.height, rect.width, 3), BACKGROUND_RGB, dtype=np.uint8)
    picture = np.where((record.design == FREE)[..., None], MAP_FREE_RGB, WALL_RGB).astype(np.uint8)
    picture = np.repeat(np.repeat(picture, cell, axis=0), cell, axis=1)
    panel[: picture.shape[0], : picture.shape[1]] = picture
    row, col, orientation = record.argmax
    ring = tuple(int(v) for v in ORIENTATION_RGB[orientation])
    centre = (int((col + 0.5) * cell), int((row + 0.5) * cell))
    cv2.circle(panel, centre, max(1, int(cell * 0.45)), ring, max(1, cell // 6))
    row, col, orientation = (int(v) for v in record.true_state)
    centre = (int((col + 0.5) * cell), int((row + 0.5) * cell))
    d_row, d_col = ORIENTATION_STEP[orientation]
    tip = (int(centre[0] + d_col * POSE_ARROW_CELLS * cell), int(centre[1] + d_row * POSE_ARROW_CELLS * cell))
    cv2.circle(panel, centre, max(1, cell // 4), TRUE_POSE_RGB, -1)
    cv2.arrowedLine(panel, centre, tip, TRUE_POSE_RGB, max(1, cell // 8), tipLength=0.4)
    return panel


def caption(record: StepRecord) -> str:
    action = "reset" if record.action is None else ACTION_NAMES[record.action]
    return (f"t={record.step} action={action} max belief={record.max_belief:.3f} "
            f"entropy={record.entropy:.2f} nats")


def draw_frame(record: StepRecord) -> np.ndarray:
    """(frame height, frame width, 3) uint8 RGB picture of one step."""
    height, width = record.design.shape
    layout = FrameLayout.for_grid(height, width, record.observation.shape)
    frame = np.full((layout.frame_height, layout.frame_width, 3), BACKGROUND_RGB, dtype=np.uint8)
    pictures = {
        "observation": _observation_panel(record.observation, max(height, width), layout.panels["observation"]),
        "likelihood": _orientation_maps(record.likelihood, record.design, layout),
        "before": _orientation_maps(record.belief_before, record.design, layout),
        "after": _orientation_maps(record.belief_after, record.design, layout),
        "map": _map_panel(record, layout),
    }
    for name, picture in pictures.items():
        rect = layout.panels[name]
        frame[rect.top: rect.top + rect.height, rect.left: rect.left + rect.width] = picture
        cv2.putText(frame, PANEL_TITLES[name], (rect.left, LABEL_PX - 4), FONT, FONT_SCALE, TEXT_RGB, 1, cv2.LINE_AA)
    cv2.putText(frame, caption(record), (GAP_PX, layout.frame_height - 4), FONT, FONT_SCALE, TEXT_RGB, 1, cv2.LINE_AA)
    return frame


def sheet_origin(index: int, frame_height: int, frame_width: int) -> tuple[int, int]:
    """(y, x) of frame `index` in a contact sheet."""
    row, col = divmod(index, SHEET_COLUMNS)
    return row * (frame_height + SHEET_GAP_PX), col * (frame_width + SHEET_GAP_PX)


def contact_sheet(frames: list[np.ndarray]) -> np.ndarray:
    """Frames of one size in rows of SHEET_COLUMNS, in order."""
    frame_height, frame_width = frames[0].shape[:2]
    rows = -(-len(frames) // SHEET_COLUMNS)
    columns = min(SHEET_COLUMNS, len(frames))
    sheet = np.full((rows * (frame_height + SHEET_GAP_PX) - SHEET_GAP_PX,
                     columns * (frame_width + SHEET_GAP_PX) - SHEET_GAP_PX, 3), BACKGROUND_RGB, dtype=np.uint8)
    for index, frame in enumerate(frames):
        y, x = sheet_origin(index, frame_height, frame_width)
        sheet[y: y + frame_height, x: x + frame_width] = frame
    return sheet
