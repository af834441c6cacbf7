"""The CLI through click's CliRunner on small budgets."""
import json

import numpy as np
from click.testing import CliRunner

from cli import main

EVAL_KEYS = {"env", "m", "l", "method", "episodes", "acc", "acc_argmax", "mean_steps", "seconds", "steps_per_second"}


def test_mazes_then_eval_json_on_that_file(tmp_path):
    runner = CliRunner()
    path = tmp_path / "set.npy"
    made = runner.invoke(main, ["mazes", "maze2d", "-m", "7", "-n", "30", "--generator", "kruskal", "--seed", "3", "-o", str(path)])
    assert made.exit_code == 0, made.output
    assert np.load(path).shape == (30, 52)
    result = runner.invoke(main, ["eval", "maze2d", "-m", "7", "-l", "10", "--method", "markov", "--mazes", str(path), "-n", "30", "--json"])
    assert result.exit_code == 0, result.output
    record = json.loads(result.stdout)
    assert set(record) == EVAL_KEYS
    assert record["episodes"] == 30 and 0.0 <= record["acc"] <= record["acc_argmax"] <= 1.0


def test_eval_one_line_on_the_shipped_set():
    result = CliRunner().invoke(main, ["eval", "maze2d", "-m", "15", "-l", "5", "--method", "markov", "-n", "20"])
    assert result.exit_code == 0, result.output
    line = result.stdout.strip()
    assert "\n" not in line and line.startswith("maze2d m=15 l=5 method=markov episodes=20 acc=")


def test_bad_input_is_one_line_on_stderr_with_exit_code_2(tmp_path):
    runner = CliRunner()
    bad = tmp_path / "bad.npy"
    np.save(bad, np.zeros((2, 10)))
    cases = [
        ["eval", "maze2d", "-m", "7", "--mazes", str(bad)],
        ["eval", "maze2d", "-m", "7", "--mazes", str(tmp_path / "missing.npy")],
        ["eval", "maze2d", "-m", "9"],
        ["eval", "maze2d", "--method", "nonsense"],
        ["eval", "maze2d", "-n", "0"],
        ["mazes", "maze2d", "-m", "8", "-o", str(tmp_path / "x.npy")],
        ["mazes", "maze2d", "-o", str(tmp_path / "no" / "dir.npy")],
    ]
    for args in cases:
        result = runner.invoke(main, args)
        assert result.exit_code == 2, (args, result.output)
        assert result.stdout == "" and result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
    assert not (tmp_path / "x.npy").exists()
