"""`anl table maze2d`: every method on every Maze2D setting, beside the paper's Table 1.

The cells, the Markdown and the CSV come from anl_ti/results_table.py; this module is
the Maze2D layout: the rows are methods, the columns (map size, episode length).
"""
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from anl_ti import results_table
from anl_ti.errors import AnlError
from anl_ti.evaluate import EvalRequest, run_eval
from anl_ti.methods.registry import BUILDERS
from anl_ti.envs.registry import env_spec
from anl_ti.paper import MAZE2D_LABELS, MAZE2D_SETTINGS, MAZE2D_TABLE

ENV = "maze2d"
# The paper's rows first, in its order, then the exact planner.
TABLE_METHODS = ("markov", "aml-fast", "aml-slow", "anl", "optimal")
CHECKPOINT_METHOD = "anl"  # evaluated from the shipped checkpoint of each setting
DEFAULT_OUTPUT = "maze2d-table.md"
COLUMN_FLAGS = ()  # no column filter: every setting of the paper's Table 1
# Rows that are not the paper's.
OWN_LABELS = {"optimal": "Optimal (exact search over the hypotheses)"}


@dataclass(frozen=True)
class TableConfig:
    methods: tuple[str, ...] = TABLE_METHODS
    episodes: int = 1000
    seed: int = 0
    settings: tuple[tuple[int, int], ...] = MAZE2D_SETTINGS


@dataclass(frozen=True)
class Cell(results_table.Cell):
    """A Maze2D cell: the row is a method, the column (map size, episode length)."""

    @property
    def method(self) -> str:
        return self.row

    @property
    def size(self) -> int:
        return self.column[0]

    @property
    def episode_length(self) -> int:
        return self.column[1]


def default_methods() -> tuple[str, ...]:
    """The table's rows."""
    return TABLE_METHODS


def check_methods(methods: tuple[str, ...]) -> None:
    if not methods:
        raise AnlError("no methods given")
    unknown = [name for name in methods if name not in BUILDERS]
    if unknown:
        raise AnlError(f"unknown method '{unknown[0]}' (choose from {', '.join(sorted(set(BUILDERS) | {CHECKPOINT_METHOD}))})")
    repeated = [name for k, name in enumerate(methods) if name in methods[:k]]
    if repeated:
        raise AnlError(f"method '{repeated[0]}' is given twice; each row once")


def table_config(names: tuple[str, ...] | None = None, episodes: int = 1000, seed: int = 0) -> TableConfig:
    """The table `anl table maze2d` asks for (names None: the default rows), checked before any work."""
    methods = default_methods() if names is None else names
    check_methods(methods)
    return TableConfig(methods=methods, episodes=episodes, seed=seed)


def cell_line(cell: Cell) -> str:
    """One cell's progress line on stderr."""
    return f"{cell.method} m={cell.size} l={cell.episode_length} {results_table.done_text(cell)}"


def shipped_policy(size: int, episode_length: int) -> Path:
    return env_spec(ENV).shipped_policy(size, episode_length)


class Maze2DLayout(results_table.TableLayout):
    cell_type = Cell
    title = "Maze2D: this project beside the paper"
    key_fields = ("method", "m", "l")
    result_fields = ("episodes", "acc", "acc_argmax", "seconds", "steps_per_second")

    @property
    def rows(self) -> tuple[str, ...]:
        return self.config.methods

    def intro(self) -> str:
        return (
            f"Each cell: accuracy (final belief certain and on the true pose) and seconds for {self.config.episodes} "
            f"episodes on the shipped Eller test sets (seed {self.config.seed}), in bold; "
            "in brackets the paper's Table 1 (accuracy; seconds per 1000 episodes). Columns: map size, episode length. "
            + results_table.machine_note()
        )

    def column_header(self, column: tuple[int, int]) -> str:
        return f"{column[0]}, {column[1]}"

    def row_label(self, row: str) -> str:
        return MAZE2D_LABELS.get(row) or OWN_LABELS.get(row, row)

    def paper(self, row: str, column: tuple[int, int]) -> tuple[float, float] | None:
        return MAZE2D_TABLE.get(row, {}).get(column)

    def skip_reason(self, row: str, column: tuple[int, int]) -> str | None:
        if row != CHECKPOINT_METHOD:
            return None
        path = shipped_policy(*column)
        if not path.is_file():
            return f"no checkpoint {path.parent.name}/{path.name}"
        return None

    def evaluate(self, row: str, column: tuple[int, int]) -> dict:
        size, length = column
        checkpoint = str(shipped_policy(size, length)) if row == CHECKPOINT_METHOD else None
        return run_eval(EvalRequest(ENV, size, length, row, episodes=self.config.episodes, seed=self.config.seed,
                                    checkpoint=checkpoint))

    def key_values(self, cell: Cell) -> tuple:
        return (cell.method, cell.size, cell.episode_length)


def run_table(config: TableConfig, report: Callable[[Cell], None] | None = None) -> list[Cell]:
    """Evaluate every method on every setting, in row order; `report` sees each cell when done."""
    check_methods(config.methods)
    return results_table.run_table(Maze2DLayout(config), report)


def format_markdown(cells: list[Cell], config: TableConfig) -> str:
    return results_table.format_markdown(Maze2DLayout(config), cells)


def format_csv(cells: list[Cell]) -> str:
    return results_table.format_csv(Maze2DLayout(TableConfig()), cells)


def write_table(cells: list[Cell], config: TableConfig, markdown_path: str | Path) -> Path:
    """Write the Markdown table and its CSV beside it, both whole or neither; returns the CSV's path."""
    return results_table.write_table(Maze2DLayout(config), cells, markdown_path)
