"""`anl plot`: the figure holds the logs' figures, bad logs give one line, no half-written file."""
import sys

import cv2
import pytest
from click.testing import CliRunner

from anl_ti.errors import AnlError
from anl_ti.render.curves import curves_figure, read_training_log
from cli import main

HEADER = "phase,seconds,steps,steps_per_second,train_acc,validation_acc,validation_acc_argmax,best_validation_acc\n"


def write_log(path, rows):
    path.write_text(HEADER + "".join(
        f"{phase},{seconds},{steps},{rate},0.5,{acc},{acc},{acc}\n" for phase, seconds, steps, rate, acc in rows))
    return path


@pytest.fixture
def two_logs(tmp_path):
    first = write_log(tmp_path / "run-a.csv", [("imitation", 60, 1000, 16.6, 0.5), ("imitation", 120, 2000, 16.6, 0.6),
                                               ("a3c", 180, 5000, 50.0, 0.7), ("a3c", 240, 8000, 50.0, 0.8)])
    second = write_log(tmp_path / "run-b.csv", [("a3c", 30, 3000, 100.0, 0.2), ("a3c", 90, 9000, 100.0, 0.4)])
    return first, second


def test_figure_holds_every_runs_points_with_the_phases_styled(two_logs):
    logs = [read_training_log(path) for path in two_logs]
    figure = curves_figure(logs)
    accuracy_by_minutes = figure.axes[0]
    lines = accuracy_by_minutes.get_lines()
    # run-a: an imitation segment and an A3C segment that starts at the imitation's last row; run-b: one segment.
    assert [tuple(line.get_xdata()) for line in lines] == [(1.0, 2.0), (2.0, 3.0, 4.0), (0.5, 1.5)]
    assert [tuple(line.get_ydata()) for line in lines] == [(0.5, 0.6), (0.6, 0.7, 0.8), (0.2, 0.4)]
    assert [line.get_linestyle() for line in lines] == ["--", "-", "-"]
    assert lines[0].get_color() == lines[1].get_color() != lines[2].get_color()
    throughput_by_steps = figure.axes[3]
    assert [tuple(line.get_xdata()) for line in throughput_by_steps.get_lines()][2] == (3000, 9000)
    legend = [text.get_text() for text in accuracy_by_minutes.get_legend().get_texts()]
    assert legend == ["run-a (imitation)", "run-a (a3c)", "run-b (a3c)"]


def test_cli_writes_a_png(two_logs, tmp_path):
    output = tmp_path / "curves.png"
    result = CliRunner().invoke(main, ["plot", *map(str, two_logs), "-o", str(output)])
    assert result.exit_code == 0, result.output
    assert "best_val=0.800" in result.output and "best_val=0.400" in result.output
    image = cv2.imread(str(output))
    assert image is not None and image.shape[0] > 300 and image.shape[1] > 500


@pytest.mark.parametrize("content", ["", "a,b\n1,2\n", HEADER, HEADER + "a3c,x,1,1,0,0.5,0.5,0.5\n"])
def test_bad_logs_give_one_line_and_no_file(tmp_path, content):
    log = tmp_path / "bad.csv"
    log.write_text(content)
    output = tmp_path / "out.png"
    result = CliRunner().invoke(main, ["plot", str(log), "-o", str(output)])
    assert result.exit_code == 2
    assert result.output.startswith("anl: error:") and result.output.count("\n") == 1
    assert not output.exists()


def test_missing_log_and_wrong_suffix(two_logs, tmp_path):
    runner = CliRunner()
    missing = runner.invoke(main, ["plot", str(tmp_path / "nope.csv"), "-o", str(tmp_path / "o.png")])
    assert missing.exit_code == 2 and "no such training log" in missing.output
    suffix = runner.invoke(main, ["plot", str(two_logs[0]), "-o", str(tmp_path / "o.jpg")])
    assert suffix.exit_code == 2 and ".png" in suffix.output


def test_without_matplotlib_the_error_names_the_extra(two_logs, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(AnlError, match=r"anl-ti\[plots\]"):
        curves_figure([read_training_log(two_logs[0])])
