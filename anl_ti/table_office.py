"""`anl table office`: the baselines, the office's ANL policies and the Maze3D transfer, lights on and off.

A row is a Maze3D table row (`METHOD:PERCEPTION`, anl_ti/table3d.py) through a perception the office
has, or `transfer:PERCEPTION`. `anl:PERCEPTION` is the policy `anl eval office --perception P` runs:
the office's own checkpoints/office-P.pt where it is shipped (scan: office-scan.pt, trained on the
office through its own depth network, the paper's setting; render-lcn: office-render-lcn.pt, the
known world's), else the Maze3D one of K = 10. `transfer:PERCEPTION` is the shipped Maze3D K = 10 policy of P on the office
without fine-tuning, as `anl transfer maze3d-to-office` runs it (scan: its default). A bare `anl` or
`transfer` sees through scan, the CLI's default perception. A
column is the lighting of the test frames; the map is always known lit (as in the paper). Every row
is tagged with its information setting, and the paper's figures stand only beside rows of the
paper's setting. Every cell runs the seeded test episodes of the one office plan as `anl eval
office` does (an AML row's the first `aml_episodes` of them, as in anl_ti/table3d.py); the paper's
figures are its Table 2 office columns.
"""
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from anl_ti import results_table
from anl_ti.conventions import LIGHTS
from anl_ti.errors import AnlError
from anl_ti.envs.registry import TRANSFERS, env_spec
from anl_ti.evaluate import eval_request, run_eval, transfer_policy, transfer_request
from anl_ti.models.anl3d import LEARNED
from anl_ti.paper import MAZE2D_LABELS, OFFICE_FROM_MAZE3D, OFFICE_SETTINGS, OFFICE_TABLE
from anl_ti.perception.registry import PERCEPTIONS
from anl_ti.table3d import (
    AML_EPISODES, AML_METHODS, BASELINES, CHECKPOINT_METHOD, PERCEPTION_LABELS, ROW_SEPARATOR, SETTINGS_NOTE,
    WITHIN_ONE, aml_episodes_text, aml_note, cell_episodes, check_episodes, check_rows, policy_note, row_name,
    shown_path, split_row,
)
from anl_ti.world.test_worlds import TEST_EPISODES

ENV = "office"
TRANSFER = "maze3d-to-office"  # the `transfer` rows' `anl transfer`
TRANSFER_ROW = "transfer"  # transfer:PERCEPTION: the Maze3D policy of PERCEPTION on the office, no fine-tuning
DEFAULT_OUTPUT = "office-table.md"
COLUMN_FLAGS = ()  # both lightings, always
DEFAULT_ROWS = (
    # The paper's setting first: the comparison with the paper.
    "markov:scan", "aml-fast:scan", "anl:scan", "transfer:scan", "explore:scan",
    "markov:hog", "markov:render", "markov:render-lcn", "explore:render", "explore:render-lcn",
    "anl:render-lcn", "transfer:render-lcn",  # the known-world references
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
    aml_episodes: int = AML_EPISODES  # the AML rows' cap on `episodes`


def parse_office_row(row: str) -> tuple[str, str]:
    """(method, perception) of a row; a bare `anl` or `transfer` sees through the default perception (scan)."""
    if row.partition(ROW_SEPARATOR)[2] == LEARNED:
        raise AnlError(f"row '{row}': no CNN is trained for the office; a learned row is Maze3D's (anl table maze3d)")
    bare = {CHECKPOINT_METHOD: env_spec(ENV).default_perception,
            TRANSFER_ROW: env_spec(TRANSFERS[TRANSFER].source).default_perception}  # `anl transfer`'s default
    return split_row(row, (*BASELINES, CHECKPOINT_METHOD, TRANSFER_ROW), OFFICE_PERCEPTIONS, bare,
                     "a bare " + ", a bare ".join(f"{method} is {row_name(method, perception)}"
                                                  for method, perception in bare.items()))


def office_table_config(names: tuple[str, ...] | None = None, episodes: int = TEST_EPISODES,
                        seed: int = 0) -> OfficeTableConfig:
    """The table `anl table office` asks for (names None: the default rows), each row by its full name, checked
    before any work."""
    rows = DEFAULT_ROWS if names is None else tuple(row_name(*parse_office_row(name)) for name in names)
    check_rows(rows, parse_office_row)
    check_episodes(episodes)
    return OfficeTableConfig(rows=rows, episodes=episodes, seed=seed)


table_config = office_table_config  # the name every table module gives it (anl_ti/results_table.py)


def cell_line(cell: results_table.Cell) -> str:
    """One cell's progress line on stderr."""
    return f"{cell.row} lights={cell.column[0]} {results_table.done_text(cell, (WITHIN_ONE[0],))}"


def office_policy(perception: str) -> Path:
    """The policy `anl:PERCEPTION` runs, as `anl eval office --perception P` picks it: the office-trained one of P
    where it is shipped, else the Maze3D one of P."""
    spec = env_spec(ENV, perception=perception)
    return spec.shipped_policy(spec.default_size, spec.default_episode_length)


def transfer_row_policy(perception: str) -> Path:
    """The Maze3D policy `transfer:PERCEPTION` runs: the shipped one of P at K = 10."""
    return transfer_policy(TRANSFER, perception)


def _row_policy(row: str) -> Path | None:
    """The policy file a row runs (None: a baseline's row)."""
    method, perception = parse_office_row(row)
    if method == CHECKPOINT_METHOD:
        return office_policy(perception)
    return transfer_row_policy(perception) if method == TRANSFER_ROW else None


class OfficeLayout(results_table.TableLayout):
    title = "The office: this project beside the paper"
    extras = (WITHIN_ONE,)
    key_fields = ("row", "method", "perception", "lights")
    result_fields = ("setting", "episodes", "acc", "acc_within1", "mean_entropy_final", "seconds",
                     "steps_per_second", "policy")
    names_setting = True

    @property
    def rows(self) -> tuple[str, ...]:
        return self.config.rows

    def intro(self) -> str:
        return (
            "Each cell, in bold: accuracy (the final belief's most likely state is the agent's cell and orientation), "
            "in brackets `acc_within1` (orientation right, cell within one of the true cell), and seconds for "
            f"{self.config.episodes} seeded test episodes"
            f"{aml_episodes_text(self.config, [parse_office_row(row)[0] for row in self.rows])} on the office plan "
            f"(seed {self.config.seed}); after it, in "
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
            return (f"{MAZE2D_LABELS[CHECKPOINT_METHOD]}, the Maze3D model without fine-tuning, "
                    f"{PERCEPTION_LABELS[perception]}")
        return f"{MAZE2D_LABELS[method]}, {PERCEPTION_LABELS[perception]}"

    def paper(self, row: str, column: tuple[str]) -> tuple[float, float] | None:
        method, _ = parse_office_row(row)
        if method == TRANSFER_ROW:
            return OFFICE_FROM_MAZE3D if column[0] == "on" else None  # the paper transferred with the lights on
        return OFFICE_TABLE.get(method, {}).get(PAPER_SETTING[column[0]])

    def skip_reason(self, row: str, column: tuple[str]) -> str | None:
        path = _row_policy(row)
        if path is not None and not path.is_file():
            return f"no checkpoint {path.parent.name}/{path.name}"
        return None

    def evaluate(self, row: str, column: tuple[str]) -> dict:
        method, perception = parse_office_row(row)
        lights = column[0]
        policy = _row_policy(row)
        common = dict(episodes=cell_episodes(self.config, method), seed=self.config.seed)
        if method == TRANSFER_ROW:
            request = transfer_request(TRANSFER, str(policy), lights, **common)
        else:
            request = eval_request(ENV, None, None, method, perception=perception, lights=lights,
                                   checkpoint=None if policy is None else str(policy), **common)
        return {**run_eval(request), "policy": "" if policy is None else shown_path(policy)}

    def key_values(self, cell: results_table.Cell) -> tuple:
        return (cell.row, *parse_office_row(cell.row), cell.column[0])

    def notes(self, cells: list[results_table.Cell]) -> list[str]:
        rows = list(dict.fromkeys(cell.row for cell in cells))
        notes = [
            SETTINGS_NOTE,
            "Perceptual models. `scan`: a horizontal depth scan read from the frame by a CNN trained on the "
            "simulator's depths, matched against the scans the map design gives every state, adapted to each world "
            "and calibrated on its memory images, times `hog`'s likelihood for the landmarks "
            "(anl_ti/perception/scan.py): the paper's setting by geometry. "
            "`hog`: histograms of oriented gradients against the memory images "
            "(anl_ti/perception/hog.py). `render`: the views rendered lit at every free state of the plan from 4 "
            "points of its cell, compared "
            "with the frame as grey thumbnails (anl_ti/perception/render.py). `render-lcn`: the same thumbnails, "
            "each locally contrast-normalised first, which leaves the surfaces and little of the light, from 9 points "
            "of each cell (a 3 x 3 grid) instead of 4, rendered with a quarter of the frame's rays (30 x 54).",
            "The paper's Markov and AML rows perceive through ImageNet ResNet-18 features, which cannot be "
            "downloaded here; its figures are in brackets beside ours.",
        ]
        methods = {parse_office_row(row)[0] for row in rows}
        if methods & set(AML_METHODS):
            notes.append(aml_note())
        for row in rows:
            method, perception = parse_office_row(row)
            row_cells = [cell for cell in cells if cell.row == row]
            if method == CHECKPOINT_METHOD:
                notes.append(policy_note(row, row_cells, f"`anl eval {ENV} --perception {perception}`'s policy"))
            elif method == TRANSFER_ROW:
                notes.append(policy_note(row, row_cells, f"`anl transfer {TRANSFER} [--lights off]` (no fine-tuning) "
                                                         "with the shipped Maze3D policy")
                             + " The paper reports its transfer with the lights on only.")
        if "explore" in methods:
            notes.append("`explore`: the scripted explore-then-turn strategy on the belief (anl_ti/methods/explore.py), "
                         "the teacher the shipped ANL policies imitated.")
        return notes


def run_table(config: OfficeTableConfig, report: Callable[[results_table.Cell], None] | None = None):
    """Evaluate every row on both lightings, in row order; `report` sees each cell when done."""
    return results_table.run_table(OfficeLayout(config), report)


def write_table(cells, config: OfficeTableConfig, markdown_path) -> Path:
    """Write the Markdown table and its CSV beside it, both whole or neither; returns the CSV's path."""
    return results_table.write_table(OfficeLayout(config), cells, markdown_path)
