"""`anl table maze2d`: every method on every Maze2D setting, beside the paper's Table 1."""
import csv
import io
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from anl_ti.errors import AnlError
from anl_ti.evaluate import EvalRequest, run_eval
from anl_ti.fileio import write_together
from anl_ti.limits import check_output_path
from anl_ti.methods.registry import BUILDERS
from anl_ti.models.checkpoint import default_checkpoint_path
from anl_ti.paper import MAZE2D_LABELS, MAZE2D_SETTINGS, MAZE2D_TABLE

ENV = "maze2d"
# The paper's rows first, in its order, then the exact planner.
TABLE_METHODS = ("markov", "aml-fast", "aml-slow", "anl", "optimal")
CHECKPOINT_METHOD = "anl"  # evaluated from the shipped checkpoint of each setting
# Rows that are not the paper's.
OWN_LABELS = {"optimal": "Optimal (exact search over the hypotheses)"}
CSV_COLUMNS = (
    "method", "m", "l", "episodes", "acc", "acc_argmax", "seconds", "steps_per_second",
    "paper_acc", "paper_seconds", "note",
)


@dataclass(frozen=True)
class TableConfig:
    methods: tuple[str, ...] = TABLE_METHODS
    episodes: int = 1000
    seed: int = 0
    settings: tuple[tuple[int, int], ...] = MAZE2D_SETTINGS


@dataclass(frozen=True)
class Cell:
    method: str
    size: int
    episode_length: int
    result: dict | None  # run_eval's dict; None when skipped
    note: str = ""  # why it was skipped

    @property
    def paper(self) -> tuple[float, float] | None:
        return MAZE2D_TABLE.get(self.method, {}).get((self.size, self.episode_length))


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


def _skip_reason(method: str, size: int, length: int) -> str | None:
    if method != CHECKPOINT_METHOD:
        return None
    path = default_checkpoint_path(ENV, size, length)
    if not path.is_file():
        return f"no checkpoint {path.parent.name}/{path.name}"
    return None


def run_table(config: TableConfig, report: Callable[[Cell], None] | None = None) -> list[Cell]:
    """Evaluate every method on every setting, in row order; `report` sees each cell when done."""
    check_methods(config.methods)
    cells = []
    for method in config.methods:
        for size, length in config.settings:
            reason = _skip_reason(method, size, length)
            if reason is None:
                checkpoint = str(default_checkpoint_path(ENV, size, length)) if method == CHECKPOINT_METHOD else None
                request = EvalRequest(ENV, size, length, method, episodes=config.episodes, seed=config.seed,
                                      checkpoint=checkpoint)
                cell = Cell(method, size, length, run_eval(request))
            else:
                cell = Cell(method, size, length, None, reason)
            cells.append(cell)
            if report is not None:
                report(cell)
    return cells


def _seconds(value: float) -> str:
    return f"{value:.3g}" if value < 100 else f"{value:.0f}"


def _cell_text(cell: Cell) -> str:
    ours = "skipped" if cell.result is None else f"**{cell.result['acc']:.3f}; {_seconds(cell.result['seconds'])} s**"
    paper = cell.paper
    return ours if paper is None else f"{ours} (paper {paper[0]:.3f}; {_seconds(paper[1])} s)"


def _mean_text(row: list[Cell]) -> str:
    """The row's mean, ours only where every cell ran (a partial mean would not compare)."""
    run = [cell.result for cell in row if cell.result is not None]
    ours = "—" if len(run) < len(row) else (
        f"**{sum(r['acc'] for r in run) / len(run):.3f}; {_seconds(sum(r['seconds'] for r in run) / len(run))} s**"
    )
    papers = [cell.paper for cell in row if cell.paper is not None]
    if len(papers) < len(row):
        return ours
    return f"{ours} (paper {sum(p[0] for p in papers) / len(papers):.3f}; {_seconds(sum(p[1] for p in papers) / len(papers))} s)"


def _rows(cells: list[Cell]) -> list[list[Cell]]:
    rows: dict[str, list[Cell]] = {}
    for cell in cells:
        rows.setdefault(cell.method, []).append(cell)
    return list(rows.values())


def format_markdown(cells: list[Cell], config: TableConfig) -> str:
    settings = [f"{m}, {length}" for m, length in config.settings]
    lines = [
        "# Maze2D: this project beside the paper",
        "",
        f"Each cell: accuracy (final belief certain and on the true pose) and seconds for {config.episodes} episodes "
        f"on the shipped Eller test sets (seed {config.seed}), in bold; "
        "in brackets the paper's Table 1 (accuracy; seconds per 1000 episodes). Columns: map size, episode length. "
        f"Seconds are wall-clock on {os.cpu_count()} CPU cores that other jobs may share "
        f"(load average {os.getloadavg()[0]:.1f} when the table was written).",
        "",
        "| method | " + " | ".join(settings) + " | mean |",
        "| --- |" + " --- |" * (len(settings) + 1),
    ]
    for row in _rows(cells):
        label = MAZE2D_LABELS.get(row[0].method) or OWN_LABELS.get(row[0].method, row[0].method)
        lines.append(f"| {label} (`{row[0].method}`) | " + " | ".join(_cell_text(c) for c in row) + f" | {_mean_text(row)} |")
    notes = list(dict.fromkeys(f"`{cell.method}` skipped: {cell.note}" for cell in cells if cell.result is None))
    if notes:
        lines += ["", *[f"- {note}" for note in notes]]
    return "\n".join(lines) + "\n"


def format_csv(cells: list[Cell]) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for cell in cells:
        r = cell.result or {}
        paper = cell.paper or ("", "")
        writer.writerow([
            cell.method, cell.size, cell.episode_length, r.get("episodes", ""), r.get("acc", ""), r.get("acc_argmax", ""),
            r.get("seconds", ""), r.get("steps_per_second", ""), paper[0], paper[1], cell.note,
        ])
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


def write_table(cells: list[Cell], config: TableConfig, markdown_path: str | Path) -> Path:
    """Write the Markdown table and its CSV beside it, both whole or neither; returns the CSV's path."""
    csv_path = csv_path_for(markdown_path)
    write_together([(markdown_path, format_markdown(cells, config).encode()), (csv_path, format_csv(cells).encode())])
    return csv_path
