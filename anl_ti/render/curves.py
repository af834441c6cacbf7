"""`anl plot`: training curves from the CSV logs that `anl train` writes beside its checkpoint.

One figure, four panels: validation accuracy and throughput (steps/s), each
against wall-clock minutes and against environment steps; one colour per run
(the legend names the log), the imitation phase dashed and A3C solid.
matplotlib is an optional extra (`pip install 'anl-ti[plots]'`).
"""
import csv
import io
from dataclasses import dataclass
from pathlib import Path

from anl_ti.errors import AnlError
from anl_ti.fileio import atomic_write, check_input_file

REQUIRED_COLUMNS = ("phase", "seconds", "steps", "steps_per_second", "validation_acc")
PHASE_STYLES = {"imitation": "--", "a3c": "-"}
FIGURE_INCHES = (11.0, 7.0)
DPI = 100
SECONDS_PER_MINUTE = 60.0


@dataclass(frozen=True)
class TrainingLog:
    """One run's validation rows, in file order."""

    name: str
    phase: tuple[str, ...]
    minutes: tuple[float, ...]
    steps: tuple[int, ...]
    steps_per_second: tuple[float, ...]
    validation_acc: tuple[float, ...]


def read_training_log(path: str | Path) -> TrainingLog:
    path = Path(path)
    check_input_file(path, "training log")  # a folder, a FIFO or a device named as such
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise AnlError(f"{path}: not a readable CSV log ({exc})") from None
    if not rows:
        raise AnlError(f"{path}: no rows (a run that never validated)")
    missing = [column for column in REQUIRED_COLUMNS if column not in rows[0]]
    if missing:
        raise AnlError(f"{path}: not a training log of anl train (missing columns {', '.join(missing)})")
    try:
        return TrainingLog(
            name=path.stem,
            phase=tuple(row["phase"] for row in rows),
            minutes=tuple(float(row["seconds"]) / SECONDS_PER_MINUTE for row in rows),
            steps=tuple(int(float(row["steps"])) for row in rows),
            steps_per_second=tuple(float(row["steps_per_second"]) for row in rows),
            validation_acc=tuple(float(row["validation_acc"]) for row in rows),
        )
    except (TypeError, ValueError) as exc:
        raise AnlError(f"{path}: a row has a value that is not a number ({exc})") from None


def _phase_segments(log: TrainingLog):
    """(phase, row indices) runs of consecutive rows of one phase; each segment starts at the last
    row of the one before, so that the curve has no gap where the phase changes."""
    start = 0
    for index in range(1, len(log.phase) + 1):
        if index == len(log.phase) or log.phase[index] != log.phase[start]:
            yield log.phase[start], list(range(max(0, start - 1), index))
            start = index


def curves_figure(logs: list[TrainingLog]):
    """The matplotlib figure of the runs (see the module docstring)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        from matplotlib import pyplot
    except ImportError:
        raise AnlError("anl plot needs matplotlib: pip install 'anl-ti[plots]'") from None
    figure, axes = pyplot.subplots(2, 2, figsize=FIGURE_INCHES, dpi=DPI)
    panels = (
        (axes[0, 0], "minutes", "validation_acc"), (axes[0, 1], "steps", "validation_acc"),
        (axes[1, 0], "minutes", "steps_per_second"), (axes[1, 1], "steps", "steps_per_second"),
    )
    labels = {"minutes": "wall clock (minutes)", "steps": "environment steps",
              "validation_acc": "validation accuracy", "steps_per_second": "steps/s"}
    colours = pyplot.rcParams["axes.prop_cycle"].by_key()["color"]
    for number, log in enumerate(logs):
        colour = colours[number % len(colours)]
        for axis, x_name, y_name in panels:
            x, y = getattr(log, x_name), getattr(log, y_name)
            labelled = set()
            for phase, rows in _phase_segments(log):
                label = None if phase in labelled else f"{log.name} ({phase})"
                labelled.add(phase)
                axis.plot([x[i] for i in rows], [y[i] for i in rows], PHASE_STYLES.get(phase, "-"), color=colour,
                          marker=".", label=label)
            axis.set_xlabel(labels[x_name])
            axis.set_ylabel(labels[y_name])
            axis.grid(alpha=0.3)
    axes[0, 0].legend(fontsize="small")
    figure.tight_layout()
    return figure


def write_curves(paths: list[str], output: str | Path) -> dict:
    """Read every log, draw them on one figure, write it as PNG atomically; the figures as a dict."""
    if Path(output).suffix.lower() != ".png":
        raise AnlError(f"{output}: the output must be a .png file")
    logs = [read_training_log(path) for path in paths]
    figure = curves_figure(logs)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    atomic_write(output, lambda f: f.write(buffer.getvalue()))
    return {
        "runs": [
            {"log": str(path), "rows": len(log.steps), "best_validation_acc": max(log.validation_acc),
             "minutes": log.minutes[-1], "steps": log.steps[-1]}
            for path, log in zip(paths, logs)
        ],
        "output": str(output),
    }
