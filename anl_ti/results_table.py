"""A results table: a method per row, a setting per column, every cell our figures beside the paper's.

A `TableLayout` says what one table is: its rows and columns, how a cell is evaluated
(or why it is skipped), the paper's figure of a cell, the header, the notes and the
CSV's fields. The functions here run a layout's cells in row order, format them as
Markdown (accuracy and seconds in bold, the paper's in brackets, a mean column) and as
CSV, and write both files together. A layout whose results name their information setting
(`names_setting`: the 3D tables) tags every row with it, and puts the paper's figures only
beside rows of the paper's setting: a known-world row is a reference, not a comparison.
`anl table maze2d` (anl_ti/table.py), `anl table maze3d` (anl_ti/table3d.py) and `anl table office`
(anl_ti/table_office.py) are three layouts; each env spec names its table's module (`EnvSpec.table`), which
offers `table_config`, `run_table`, `write_table`, `cell_line`, `DEFAULT_OUTPUT` and `COLUMN_FLAGS` (`table_of`).
"""
import csv
import importlib
import io
import os
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from anl_ti.errors import AnlError
from anl_ti.fileio import write_together
from anl_ti.limits import check_output_path
from anl_ti.perception.known_map import SETTING_LABELS, Setting

PAPER_FIELDS = ("paper_acc", "paper_seconds")
NOTE_FIELD = "note"
SECONDS_DIGITS = 3  # significant digits of a figure under SECONDS_WHOLE seconds
SECONDS_WHOLE = 100  # from here on, whole seconds


@dataclass(frozen=True)
class Cell:
    row: str  # the row's name, as the command line gives it
    column: tuple  # the setting
    result: dict | None  # run_eval's dict; None when skipped
    note: str = ""  # why it was skipped
    paper: tuple[float, float] | None = None  # the paper's (accuracy, seconds per 1000 episodes)

    @property
    def setting(self) -> Setting | None:
        """What the cell's method knew of the map (None: skipped, or a table whose results do not say)."""
        named = (self.result or {}).get("setting")
        return None if named is None else Setting(named)

    @property
    def compared(self) -> tuple[float, float] | None:
        """The paper's figure where it compares: beside a cell of the paper's setting (or of a table
        without settings); None beside a known-world cell, a reference."""
        return None if self.setting == Setting.KNOWN_WORLD else self.paper


class TableLayout(ABC):
    """What one table is. `extras` are (result key, label) figures shown beside the accuracy."""

    cell_type: type = Cell
    title: str = ""
    extras: tuple[tuple[str, str], ...] = ()
    key_fields: tuple[str, ...] = ()  # the CSV's leading columns: what names the cell
    result_fields: tuple[str, ...] = ()  # the CSV's columns taken from the cell's result
    names_setting: bool = False  # every row tagged with its results' information setting

    def __init__(self, config):
        self.config = config  # the table's config: its `settings` are the columns

    @property
    @abstractmethod
    def rows(self) -> tuple[str, ...]: ...

    @property
    def columns(self) -> tuple[tuple, ...]:
        return self.config.settings

    @abstractmethod
    def intro(self) -> str:
        """The paragraph under the title: what a cell holds."""

    @abstractmethod
    def column_header(self, column: tuple) -> str: ...

    @abstractmethod
    def row_label(self, row: str) -> str: ...

    @abstractmethod
    def paper(self, row: str, column: tuple) -> tuple[float, float] | None: ...

    @abstractmethod
    def skip_reason(self, row: str, column: tuple) -> str | None:
        """Why the cell cannot run in this checkout (e.g. a missing checkpoint); None when it can."""

    @abstractmethod
    def evaluate(self, row: str, column: tuple) -> dict:
        """The cell's result: run_eval's dict, with any fields of the layout's own."""

    @abstractmethod
    def key_values(self, cell: Cell) -> tuple:
        """The values of `key_fields` for the cell."""

    def notes(self, cells: list[Cell]) -> list[str]:
        """Notes under the table, before the skipped cells' ones."""
        return []


def table_of(env: str):
    """The module of `anl table ENV`, as the kind's spec names it (None: the kind has no table)."""
    from anl_ti.envs.registry import env_spec

    name = env_spec(env).table
    return None if name is None else importlib.import_module(name)


def table_request(env: str, names: tuple[str, ...] | None, episodes: int, seed: int, columns: dict):
    """(the table's module, its config) that `anl table ENV` asks for: `names` the rows (None: the default ones),
    `columns` the column filters given (flag -> values), those the table does not take refused in one line."""
    from anl_ti.envs.registry import ENV_NAMES

    kind = table_of(env)
    if kind is None:
        raise AnlError(f"no table for {env}")
    refused = [flag for flag, given in columns.items() if given and flag not in kind.COLUMN_FLAGS]
    if refused:
        takes = [name for name in ENV_NAMES if set(refused) <= set(getattr(table_of(name), "COLUMN_FLAGS", ()))]
        raise AnlError(f"{', '.join('--' + flag for flag in refused)}: for {' and '.join(takes)} only, not {env}")
    return kind, kind.table_config(names, episodes, seed, **{flag: tuple(columns[flag]) for flag in kind.COLUMN_FLAGS})


def done_text(cell: Cell, extras: tuple[str, ...] = ()) -> str:
    """A cell's progress line after its name: accuracy, the `extras` figures and seconds, or why it was skipped."""
    if cell.result is None:
        return f"skipped: {cell.note}"
    shown = "".join(f" {key}={cell.result[key]:.3f}" for key in extras)
    return f"acc={cell.result['acc']:.3f}{shown} time={cell.result['seconds']:.2f}s"


def run_table(layout: TableLayout, report: Callable[[Cell], None] | None = None) -> list[Cell]:
    """Evaluate every cell, in row order; `report` sees each cell when done."""
    cells = []
    for row in layout.rows:
        for column in layout.columns:
            reason = layout.skip_reason(row, column)
            result = layout.evaluate(row, column) if reason is None else None
            cell = layout.cell_type(row, column, result, reason or "", layout.paper(row, column))
            cells.append(cell)
            if report is not None:
                report(cell)
    return cells


def machine_note() -> str:
    """The sentence every table's intro ends with: where its seconds were measured."""
    return (f"Seconds are wall-clock on {os.cpu_count()} CPU cores that other jobs may share "
            f"(load average {os.getloadavg()[0]:.1f} when the table was written).")


def seconds_text(value: float) -> str:
    return f"{value:.{SECONDS_DIGITS}g}" if value < SECONDS_WHOLE else f"{value:.0f}"


def _figures_text(layout: TableLayout, results: list[dict]) -> str:
    """The mean accuracy (its extras in brackets) and seconds of the results, in bold."""
    def mean(key: str) -> float:
        return sum(r[key] for r in results) / len(results)

    extras = "".join(f" ({mean(key):.3f} {label})" for key, label in layout.extras)
    return f"**{mean('acc'):.3f}{extras}; {seconds_text(mean('seconds'))} s**"


def _paper_text(papers: list[tuple[float, float]]) -> str:
    accuracy = sum(p[0] for p in papers) / len(papers)
    seconds = sum(p[1] for p in papers) / len(papers)
    return f"(paper {accuracy:.3f}; {seconds_text(seconds)} s)"


def _cell_text(layout: TableLayout, cell: Cell) -> str:
    ours = "skipped" if cell.result is None else _figures_text(layout, [cell.result])
    # A cell merged in from a run on another number of episodes says so: its seconds are of those.
    if cell.result is not None and cell.result["episodes"] != layout.config.episodes:
        ours += f" ({cell.result['episodes']} episodes)"
    return ours if cell.compared is None else f"{ours} {_paper_text([cell.compared])}"


def _mean_text(layout: TableLayout, row: list[Cell]) -> str:
    """The row's mean, ours only where every cell ran (a partial mean would not compare)."""
    run = [cell.result for cell in row if cell.result is not None]
    ours = "—" if len(run) < len(row) else _figures_text(layout, run)
    papers = [cell.compared for cell in row if cell.compared is not None]
    return ours if len(papers) < len(row) else f"{ours} {_paper_text(papers)}"


def setting_text(row: list[Cell]) -> str:
    """A row's tag: the settings of its cells that ran ("—" where none did)."""
    settings = list(dict.fromkeys(cell.setting for cell in row if cell.setting is not None))
    return ", ".join(SETTING_LABELS[setting] for setting in settings) or "—"


def _rows(cells: list[Cell]) -> list[list[Cell]]:
    rows: dict[str, list[Cell]] = {}
    for cell in cells:
        rows.setdefault(cell.row, []).append(cell)
    return list(rows.values())


def format_markdown(layout: TableLayout, cells: list[Cell]) -> str:
    headers = [layout.column_header(column) for column in layout.columns]
    tag = ["setting"] if layout.names_setting else []
    lines = [
        f"# {layout.title}",
        "",
        layout.intro(),
        "",
        "| " + " | ".join(["method", *tag, *headers, "mean"]) + " |",
        "|" + " --- |" * (len(tag) + len(headers) + 2),
    ]
    for row in _rows(cells):
        texts = [f"{layout.row_label(row[0].row)} (`{row[0].row}`)", *([setting_text(row)] if tag else []),
                 *(_cell_text(layout, cell) for cell in row), _mean_text(layout, row)]
        lines.append("| " + " | ".join(texts) + " |")
    skipped = list(dict.fromkeys(f"`{cell.row}` skipped: {cell.note}" for cell in cells if cell.result is None))
    notes = layout.notes(cells) + skipped
    if notes:
        lines += ["", *[f"- {note}" for note in notes]]
    return "\n".join(lines) + "\n"


def format_csv(layout: TableLayout, cells: list[Cell]) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow((*layout.key_fields, *layout.result_fields, *PAPER_FIELDS, NOTE_FIELD))
    for cell in cells:
        result = cell.result or {}
        paper = cell.compared or ("", "")
        writer.writerow([*layout.key_values(cell), *(result.get(name, "") for name in layout.result_fields), *paper,
                         cell.note])
    return out.getvalue()


def csv_path_for(markdown_path: str | Path) -> Path:
    path = Path(markdown_path)
    if path.suffix != ".md":
        raise AnlError(f"{path}: the table's output must end in .md (the CSV goes beside it)")
    return path.with_suffix(".csv")


def check_output(markdown_path: str | Path) -> None:
    """Fail before any work when the table could not be written there."""
    check_output_path(markdown_path, "table")
    check_output_path(csv_path_for(markdown_path), "table's CSV")


def write_table(layout: TableLayout, cells: list[Cell], markdown_path: str | Path) -> Path:
    """Write the Markdown table and its CSV beside it, both whole or neither; returns the CSV's path."""
    csv_path = csv_path_for(markdown_path)
    write_together([(markdown_path, format_markdown(layout, cells).encode()),
                    (csv_path, format_csv(layout, cells).encode())])
    return csv_path
