"""`anl table office`: the baselines, the office-trained ANL model and the Maze3D transfer, lights on and off.

A row is a Maze3D table row (`METHOD:PERCEPTION`, or `anl`: the office checkpoint
checkpoints/office-render-lcn.pt, seeing through the perception it was trained with) or `transfer`:
the shipped Maze3D K = 10 checkpoint checkpoints/maze3d-k10-render-lcn.pt on the office without
fine-tuning, as `anl transfer maze3d-to-office --checkpoint` runs it (both the known-world references). A column is the lighting of the test frames; the map is always
known lit (as in the paper). Every row is tagged with its information setting, and the paper's
figures stand only beside rows of the paper's setting (anl_ti/table3d.py). Every cell runs the 1000 seeded test episodes of the one
office plan as `anl eval office` does; the paper's figures are its Table 2 office columns.
"""
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from anl_ti import results_table
from anl_ti.conventions import LIGHTS
from anl_ti.errors import AnlError
from anl_ti.envs.registry import env_spec
from anl_ti.evaluate import eval_request, run_eval, transfer_policy, transfer_request
from anl_ti.models.anl3d import LEARNED
from anl_ti.paper import MAZE2D_LABELS, OFFICE_FROM_MAZE3D, OFFICE_SETTINGS, OFFICE_TABLE
from anl_ti.perception.registry import PERCEPTIONS
from anl_ti.table3d import (
    ANL_PERCEPTION, BASELINES, CHECKPOINT_METHOD, PERCEPTION_LABELS, ROW_SEPARATOR, SETTINGS_NOTE, WITHIN_ONE,
    check_episodes, check_rows, parse_row, shown_path, unknown_row,
)
from anl_ti.world.test_worlds import TEST_EPISODES

ENV = "office"
TRANSFER = "maze3d-to-office"  # the `transfer` row's `anl transfer`
TRANSFER_ROW = "transfer"  # the Maze3D model on the office, no fine-tuning
DEFAULT_OUTPUT = "office-table.md"
COLUMN_FLAGS = ()  # both lightings, always
DEFAULT_ROWS = (
    "markov:scan", "explore:scan", "markov:hog", "markov:render", "markov:render-lcn",
    "explore:render", "explore:render-lcn", CHECKPOINT_METHOD, TRANSFER_ROW,
)
COLUMNS = tuple((lights,) for lights in LIGHTS)
PAPER_SETTING = dict(zip(LIGHTS, OFFICE_SETTINGS))  # our lights on / off: the paper's "lights" / "no lights"
OFFICE_PERCEPTIONS = tuple(perception for perception in PERCEPTIONS if perception != LEARNED)  # no CNN for the office


@dataclass(frozen=True)
class OfficeTableConfig:
    rows: tuple[str, ...] = DEFAULT_ROWS
    episodes: int = TEST_EPISODES
    seed: int = 0
    settings: tuple[tuple[str], ...] = COLUMNS


def parse_office_row(row: str) -> tuple[str, str | None]:
    """(method, perception) of a row; `anl` and `transfer` see through their checkpoints' (None here)."""
    if row == TRANSFER_ROW:
        return row, None
    method, separator, perception = row.partition(ROW_SEPARATOR)
    if perception == LEARNED:
        raise AnlError(f"row '{row}': no CNN is trained for the office; a learned row is Maze3D's (anl table maze3d)")
    if row != CHECKPOINT_METHOD and method != CHECKPOINT_METHOD and (
            not separator or method not in BASELINES or perception not in OFFICE_PERCEPTIONS):
        raise unknown_row(row, OFFICE_PERCEPTIONS, f"or {CHECKPOINT_METHOD}, or {TRANSFER_ROW}")
    return parse_row(row)


def office_table_config(names: tuple[str, ...] | None = None, episodes: int = TEST_EPISODES,
                        seed: int = 0) -> OfficeTableConfig:
    """The table `anl table office` asks for (names None: the default rows), checked before any work."""
    rows = DEFAULT_ROWS if names is None else names
    check_rows(rows, parse_office_row)
    check_episodes(episodes)
    return OfficeTableConfig(rows=tuple(rows), episodes=episodes, seed=seed)


table_config = office_table_config  # the name every table module gives it (anl_ti/results_table.py)


def cell_line(cell: results_table.Cell) -> str:
    """One cell's progress line on stderr."""
    return f"{cell.row} lights={cell.column[0]} {results_table.done_text(cell, (WITHIN_ONE[0],))}"


def office_policy() -> Path:
    """The office-trained checkpoint the `anl` row runs: the known-world one (through ANL_PERCEPTION)."""
    spec = env_spec(ENV, perception=ANL_PERCEPTION)
    return spec.shipped_policy(spec.default_size, spec.default_episode_length)


def transfer_row_policy() -> Path:
    """The Maze3D checkpoint the `transfer` row runs: the known-world one of K = 10."""
    return transfer_policy(TRANSFER, ANL_PERCEPTION)


class OfficeLayout(results_table.TableLayout):
    title = "The office: this project beside the paper"
    extras = (WITHIN_ONE,)
    key_fields = ("row", "method", "perception", "lights")
    result_fields = ("setting", "episodes", "acc", "acc_within1", "mean_entropy_final", "seconds",
                     "steps_per_second")
    names_setting = True

    @property
    def rows(self) -> tuple[str, ...]:
        return self.config.rows

    def intro(self) -> str:
        return (
            "Each cell, in bold: accuracy (the final belief's most likely state is the agent's cell and orientation), "
            "in brackets `acc_within1` (orientation right, cell within one of the true cell), and seconds for "
            f"{self.config.episodes} seeded test episodes on the office plan (seed {self.config.seed}); after it, in "
            "brackets, the paper's Table 2 office figure (accuracy; seconds per 1000 episodes), beside the rows of "
            "the paper's setting only. Columns: the test "
            "frames lit with the office's ceiling panels (lights on) or by a dim ambient and its windows (lights "
            "off); the map, and so every memory image and rendered view, is always known lit. "
            + results_table.machine_note()
        )

    def column_header(self, column: tuple[str]) -> str:
        return f"lights {column[0]}"

    def row_label(self, row: str) -> str:
        method, perception = parse_office_row(row)
        if method == TRANSFER_ROW:
            return f"{MAZE2D_LABELS[CHECKPOINT_METHOD]}, the Maze3D model without fine-tuning"
        label = MAZE2D_LABELS[method]
        if method == CHECKPOINT_METHOD:
            return f"{label}, trained on the office"
        return f"{label}, {PERCEPTION_LABELS[perception]}"

    def paper(self, row: str, column: tuple[str]) -> tuple[float, float] | None:
        method, _ = parse_office_row(row)
        if method == TRANSFER_ROW:
            return OFFICE_FROM_MAZE3D if column[0] == "on" else None  # the paper transferred with the lights on
        return OFFICE_TABLE.get(method, {}).get(PAPER_SETTING[column[0]])

    def skip_reason(self, row: str, column: tuple[str]) -> str | None:
        method, _ = parse_office_row(row)
        path = {CHECKPOINT_METHOD: office_policy, TRANSFER_ROW: transfer_row_policy}.get(method)
        path = None if path is None else path()
        if path is not None and not path.is_file():
            return f"no checkpoint {path.parent.name}/{path.name}"
        return None

    def evaluate(self, row: str, column: tuple[str]) -> dict:
        method, perception = parse_office_row(row)
        lights = column[0]
        common = dict(episodes=self.config.episodes, seed=self.config.seed)
        if method == TRANSFER_ROW:
            request = transfer_request(TRANSFER, str(transfer_row_policy()), lights, **common)
        else:
            request = eval_request(ENV, None, None, method, perception=perception, lights=lights, **common)
        return run_eval(request)

    def key_values(self, cell: results_table.Cell) -> tuple:
        method, perception = parse_office_row(cell.row)
        perception = perception or (cell.result or {}).get("perception", "")
        return (cell.row, method, perception, cell.column[0])

    def notes(self, cells: list[results_table.Cell]) -> list[str]:
        rows = list(dict.fromkeys(cell.row for cell in cells))
        notes = [
            SETTINGS_NOTE,
            "Perceptual models. `hog`: histograms of oriented gradients against the memory images "
            "(anl_ti/perception/hog.py). `render`: the views rendered lit at every free state of the plan from 4 "
            "points of its cell, compared "
            "with the frame as grey thumbnails (anl_ti/perception/render.py). `render-lcn`: the same thumbnails, "
            "each locally contrast-normalised first, which leaves the surfaces and little of the light, from 9 points "
            "of each cell (a 3 x 3 grid) instead of 4, rendered with a quarter of the frame's rays (30 x 54).",
            "The paper's Markov and AML rows perceive through ImageNet ResNet-18 features, which cannot be "
            "downloaded here; its figures are in brackets beside ours.",
        ]
        through = {cell.row: f", seeing through `{cell.result['perception']}`"
                   for cell in cells if cell.result is not None}
        if CHECKPOINT_METHOD in rows:
            notes.append(f"`{CHECKPOINT_METHOD}`: {shown_path(office_policy())} (checkpoints/README.md)"
                         f"{through.get(CHECKPOINT_METHOD, '')}.")
        if TRANSFER_ROW in rows:
            notes.append(f"`{TRANSFER_ROW}`: `anl transfer {TRANSFER} [--lights off]`, the shipped "
                         f"{shown_path(transfer_row_policy())}{through.get(TRANSFER_ROW, '')}; the paper "
                         "reports its transfer with the lights on only.")
        if any(parse_office_row(row)[0] == "explore" for row in rows):
            notes.append("`explore`: the scripted explore-then-turn strategy on the belief (anl_ti/methods/explore.py), "
                         "the teacher the shipped ANL policies imitated.")
        return notes


def run_table(config: OfficeTableConfig, report: Callable[[results_table.Cell], None] | None = None):
    """Evaluate every row on both lightings, in row order; `report` sees each cell when done."""
    return results_table.run_table(OfficeLayout(config), report)


def write_table(cells, config: OfficeTableConfig, markdown_path) -> Path:
    """Write the Markdown table and its CSV beside it, both whole or neither; returns the CSV's path."""
    return results_table.write_table(OfficeLayout(config), cells, markdown_path)
