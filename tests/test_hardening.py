"""Every command's inputs and outputs (issue 12): each bad input is one `anl: error:` line on stderr with
exit code 2 and leaves no file; JSON is valid; paired outputs are whole or absent; the inputs that used to
hang are refused before any work. No test here trains or evaluates at size: refusals come first."""
import csv
import json
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from anl_ti import limits
from anl_ti.datasets import HeldOut, TrainingMazes, load_test_set
from anl_ti.errors import AnlError
from anl_ti.maze import MazeSet, reachable_cells, save_maze_set
from anl_ti.models.checkpoint import save_checkpoint
from anl_ti.models.policy2d import Policy2D
from anl_ti.train.a3c import adam_state_to_save, new_adam_state
from cli import main

REPO = Path(__file__).resolve().parents[1]
SEED_TOO_BIG = str(2**63)
SEED_2_64 = "18446744073709551616"
HANG_GUARD_S = 20  # an in-process command that has not refused by then is hanging
SUBPROCESS_TIMEOUT_S = 10  # the inputs below used to run for 30 s or never end; refusing takes a fraction of this
TRAIN = ["train", "maze2d", "-m", "7", "-l", "5", "-j", "1", "--envs", "4", "--validation", "10"]


@contextmanager
def _hang_guard():
    """Fail (not hang) a test whose command blocks: SIGALRM after HANG_GUARD_S."""
    def expire(signum, frame):
        raise TimeoutError("the command did not refuse in time")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(HANG_GUARD_S)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def _files(folder: Path) -> set:
    return {path.relative_to(folder) for path in folder.rglob("*")}


def _refused(args, folder: Path, runner=None):
    """Run `anl ARGS` in `folder`; assert the contract: exit 2, one `anl: error:` line, no stdout, no new file."""
    runner = runner or CliRunner()
    before = _files(folder)
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        with _hang_guard():
            result = runner.invoke(main, args)
    finally:
        os.chdir(cwd)
    assert result.exit_code == 2, (args, result.output, result.exception)
    assert result.stdout == "", (args, result.stdout)
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("anl: error: "), (args, result.stderr)
    assert "Traceback" not in result.stderr
    assert _files(folder) == before, (args, _files(folder) - before)
    return lines[0]


# ------------------------------------------------------------------ numeric ranges

RANGES = [
    # mazes: sizes, counts, seeds
    ["mazes", "maze2d", "-m", "-7", "-o", "x.npy"],
    ["mazes", "maze2d", "-m", "8", "-o", "x.npy"],
    ["mazes", "maze2d", "-m", "3", "-o", "x.npy"],
    ["mazes", "maze2d", "-m", "100001", "-o", "x.npy"],
    ["mazes", "maze2d", "-m", "53", "-o", "x.npy"],
    ["mazes", "maze2d", "-n", "0", "-o", "x.npy"],
    ["mazes", "maze2d", "-n", "-5", "-o", "x.npy"],
    ["mazes", "maze2d", "-m", "51", "-n", "10000000000", "-o", "x.npy"],  # ~400 TB: the memory estimate
    ["mazes", "maze2d", "--seed", "-1", "-o", "x.npy"],
    ["mazes", "maze2d", "--seed", SEED_TOO_BIG, "-o", "x.npy"],
    ["mazes", "maze2d", "--seed", "1.5", "-o", "x.npy"],
    ["mazes", "maze2d", "-n", "nan", "-o", "x.npy"],
    # eval
    ["eval", "maze2d", "-m", "-7", "--method", "markov"],
    ["eval", "maze2d", "-l", "0", "--method", "markov"],
    ["eval", "maze2d", "-l", "-3", "--method", "markov"],
    ["eval", "maze2d", "-l", "1000000000", "--method", "markov"],
    ["eval", "maze2d", "-n", "-1", "--method", "markov"],
    ["eval", "maze2d", "--method", "markov", "--seed", "-1"],
    ["eval", "maze2d", "--method", "anl", "--seed", SEED_2_64],
    ["eval", "maze2d", "--method", "aml", "--lookahead", "0"],
    ["eval", "maze2d", "--method", "aml", "--lookahead", "1000"],
    ["eval", "maze2d", "--method", "aml", "--greedy", "0"],
    ["eval", "maze2d", "--method", "aml", "--max-states", "0"],
    ["eval", "maze2d", "--method", "aml", "--max-states", "99999999999999999999"],
    # table
    ["table", "maze2d", "-n", "0", "--methods", "markov", "--out", "t.md"],
    ["table", "maze2d", "-n", "1001", "--methods", "markov", "--out", "t.md"],
    ["table", "maze2d", "--seed", "-1", "--methods", "markov", "--out", "t.md"],
    ["table", "maze2d", "--seed", SEED_2_64, "--methods", "markov", "--out", "t.md"],
    ["table", "maze3d", "-n", "0", "--method", "markov:hog", "--out", "t.md"],
    ["table", "maze3d", "-n", "1001", "--method", "markov:hog", "--out", "t.md"],
    ["table", "maze3d", "--landmarks", "3", "--method", "markov:hog", "--out", "t.md"],
    ["table", "maze3d", "--seed", "-1", "--method", "markov:hog", "--out", "t.md"],
    # render
    ["render", "maze3d", "--seed", "-1", "-o", "x.png"],
    ["render", "maze3d", "--seed", SEED_TOO_BIG, "-o", "x.png"],
    # train
    ["train", "maze2d", "-m", "-7", "--steps", "10"],
    ["train", "maze2d", "-m", "5", "--steps", "10"],
    ["train", "maze2d", "-m", "8", "--steps", "10"],
    ["train", "maze2d", "-l", "0", "--steps", "10"],
    ["train", "maze2d", "-l", "100000000", "--steps", "10"],
    ["train", "maze2d", "-j", "0", "--steps", "10"],
    ["train", "maze2d", "-j", "100000", "--steps", "10"],
    ["train", "maze2d", "--envs", "0", "--steps", "10"],
    ["train", "maze2d", "--envs", "100000000", "--steps", "10"],
    ["train", "maze2d", "--minutes", "nan"],
    ["train", "maze2d", "--minutes", "inf"],
    ["train", "maze2d", "--minutes", "0"],
    ["train", "maze2d", "--minutes", "-1"],
    ["train", "maze2d", "--steps", "0"],
    ["train", "maze2d", "--steps", "-10"],
    ["train", "maze2d"],  # no budget
    ["train", "maze2d", "--steps", "10", "--lr", "0"],
    ["train", "maze2d", "--steps", "10", "--lr", "nan"],
    ["train", "maze2d", "--steps", "10", "--lr", "-1"],
    ["train", "maze2d", "--steps", "10", "--lr", "1e30"],
    ["train", "maze2d", "--steps", "10", "--entropy", "-1"],
    ["train", "maze2d", "--steps", "10", "--entropy", "inf"],
    ["train", "maze2d", "--steps", "10", "--teacher", "optimal", "--teacher-minutes", "-1"],
    ["train", "maze2d", "--steps", "10", "--teacher", "optimal", "--teacher-minutes", "nan"],
    ["train", "maze2d", "--steps", "10", "--eval-every", "0"],
    ["train", "maze2d", "--steps", "10", "--eval-every", "-5"],
    ["train", "maze2d", "--steps", "10", "--eval-every", "nan"],
    ["train", "maze2d", "--steps", "10", "--validation", "0"],
    ["train", "maze2d", "--steps", "10", "--validation", "-3"],
    ["train", "maze2d", "--steps", "10", "--validation", "100000000"],
    ["train", "maze2d", "--steps", "10", "--seed", "-1"],
    ["train", "maze2d", "--steps", "10", "--seed", SEED_2_64],
    # bench
    ["bench", "filter", "-n", "0"],
    ["bench", "filter", "-n", "1001"],
    ["bench", "render", "--batch", "0"],
    ["bench", "render", "--batch", "-1"],
    ["bench", "render", "--batch", "100000000"],
    ["bench", "optimal", "--setting", "7", "0"],
    ["bench", "optimal", "--setting", "7", "-1"],
    ["bench", "optimal", "--setting", "8", "15", "-n", "2"],
    ["bench", "optimal", "-n", "0"],
    ["bench", "optimal", "-n", "5000"],
    ["bench", "eval3d", "--worlds", "0"],
    ["bench", "eval3d", "--worlds", "21"],
    ["bench", "eval3d", "--episodes-per-world", "51"],
    ["bench", "eval3d", "--landmarks", "3"],
    # click's own usage errors, one line too
    ["mazes", "maze2d"],
    ["eval", "maze3d", "--landmarks", "7"],
    ["nonsense"],
    ["eval", "maze2d", "--no-such-option"],
]


def _no_work(*args, **kwargs):
    raise AssertionError("the command started its work before refusing")


@pytest.fixture
def no_work(monkeypatch):
    """Every command's work replaced by a failure: a refusal must come before it."""
    import anl_ti.bench.eval3d as bench_eval3d
    import anl_ti.bench.filter as bench_filter
    import anl_ti.bench.optimal as bench_optimal
    import anl_ti.bench.render as bench_render
    import anl_ti.evaluate as evaluate
    import anl_ti.maze as maze
    import anl_ti.render.sheet as sheet
    import anl_ti.table as table
    import anl_ti.table3d as table3d
    import anl_ti.train.a3c as a3c

    for module, name in ((maze, "generate_maze_set"), (evaluate, "evaluate"), (table, "run_table"),
                         (table3d, "run_table"), (bench_eval3d, "bench_eval3d"),
                         (sheet, "render_sheet"), (a3c, "_workers_phase"), (a3c, "_Validator"),
                         (bench_filter, "bench_filter"), (bench_render, "bench_render"), (bench_optimal, "warm_up")):
        monkeypatch.setattr(module, name, _no_work)


@pytest.mark.parametrize("args", RANGES, ids=[" ".join(a) for a in RANGES])
def test_out_of_range_options_are_refused_before_any_work(args, tmp_path, no_work):
    _refused(args, tmp_path)


def test_ranges_are_documented_in_help():
    runner = CliRunner()
    for command, shown in ((["mazes"], "5<=x<=51"), (["eval"], "1<=x<=1000"), (["train"], "0<x<="),
                           (["table"], "0<=x<=9223372036854775807"), (["bench", "render"], "1<=x<=65536")):
        result = runner.invoke(main, [*command, "--help"])
        assert result.exit_code == 0 and shown in result.stdout, (command, result.stdout)


HANGS = [
    ["eval", "maze2d", "-l", "1000000000", "--method", "markov"],
    ["train", "maze2d", "-l", "100000000", "--steps", "10"],
    ["train", "maze2d", "--envs", "100000000", "--steps", "10"],
    ["train", "maze2d", "-m", "5", "--steps", "10"],
    ["train", "maze2d", "--minutes", "nan"],
    ["train", "maze2d", "--steps", "10", "--validation", "100000000"],
    ["bench", "render", "--batch", "100000000"],
    ["mazes", "maze2d", "-m", "100001", "-o", "x.npy"],
]


@pytest.mark.parametrize("args", HANGS, ids=[" ".join(a) for a in HANGS])
def test_inputs_that_hung_are_refused_at_once(args, tmp_path):
    """In a process of its own: it exits 2 well inside a timeout that the old hangs (30 s or forever) overran."""
    completed = subprocess.run([sys.executable, "-c", "from cli import main; main()", *args], cwd=tmp_path,
                               env={**os.environ, "PYTHONPATH": str(REPO)}, capture_output=True, text=True,
                               timeout=SUBPROCESS_TIMEOUT_S)
    assert completed.returncode == 2 and completed.stderr.startswith("anl: error: ")
    assert completed.stderr.count("\n") == 1 and list(tmp_path.iterdir()) == []


def test_memory_estimates_above_the_available_memory_are_refused_with_the_estimate(tmp_path, no_work, monkeypatch):
    monkeypatch.setattr(limits, "available_memory", lambda: 1024)  # 1 KiB
    for args in (["mazes", "maze2d", "-n", "1000", "-o", "x.npy"],
                 ["eval", "maze2d", "--method", "aml", "--lookahead", "10", "--max-states", "100"],
                 ["train", "maze2d", "--steps", "10"],
                 ["bench", "render", "--batch", "1024"]):
        line = _refused(args, tmp_path)
        assert "needs about" in line and "available" in line, line


# ---------------------------------------------------------------------- input files


def _maze_inputs(folder: Path) -> dict:
    good = load_test_set(7).subset(3)
    array = np.concatenate([good.designs.reshape(3, -1), good.starts], axis=1).astype(np.float64)
    np.savez(folder / "archive.npz", mazes=array)
    (folder / "folder.npy").mkdir()
    os.mkfifo(folder / "fifo.npy")
    np.save(folder / "complex.npy", array.astype(np.complex128))
    np.save(folder / "empty-rows.npy", np.zeros((0, 52)))
    (folder / "text.npy").write_text("this is not an array\n")
    (folder / "empty.npy").write_bytes(b"")
    np.save(folder / "object.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    np.save(folder / "strings.npy", np.array([["a"] * 52]))
    np.save(folder / "one-d.npy", np.zeros(52))
    with open(folder / "forged.npy", "wb") as f:  # a header that announces 378 TiB
        np.lib.format.write_array_header_1_0(f, {"descr": "<f8", "fortran_order": False, "shape": (10**12, 52)})
        f.write(bytes(64))
    return {
        "archive.npz": "zip archive", "folder.npy": "is a directory", "fifo.npy": "FIFO",
        "complex.npy": "real (integer or float)", "empty-rows.npy": "no mazes (0 rows)", "text.npy": "no NumPy header",
        "empty.npy": "empty", "object.npy": "pickled", "strings.npy": "real (integer or float)", "one-d.npy": "2-D", "forged.npy": "truncated",
        "missing.npy": "no such maze file",
    }


def test_bad_maze_files_get_their_own_messages(tmp_path):
    cases = _maze_inputs(tmp_path)
    for name, message in cases.items():
        line = _refused(["eval", "maze2d", "-m", "7", "--method", "markov", "--mazes", name], tmp_path)
        assert message in line, (name, line)


def _policy_state() -> dict:
    return {key: value.clone() for key, value in Policy2D(7, 5).state_dict().items()}


def _checkpoint_inputs(folder: Path) -> dict:
    (folder / "text.pt").write_text("not a checkpoint\n")
    np.save(folder / "array.npy", np.zeros(3))
    (folder / "folder.pt").mkdir()
    os.mkfifo(folder / "fifo.pt")
    (folder / "empty.pt").write_bytes(b"")
    torch.save({"format": "anl-ti/policy2d", "version": 1, "size": 7, "episode_length": 5}, folder / "no-model.pt")
    for name, bad in (("nan.pt", float("nan")), ("inf.pt", float("inf"))):
        state = _policy_state()
        state["actor_linear.weight"][0, 0] = bad
        save_checkpoint(folder / name, {"size": 7, "episode_length": 5, "model": state})
    torch.save(torch.zeros(3), folder / "tensor.pt")
    return {
        "text.pt": "not a PyTorch file", "array.npy": "NumPy .npy array", "/etc/passwd": "not a PyTorch file",
        "folder.pt": "is a directory", "fifo.pt": "FIFO", "empty.pt": "empty", "no-model.pt": "no 'model'",
        "nan.pt": "non-finite", "inf.pt": "non-finite", "tensor.pt": "not a checkpoint", "missing.pt": "no such checkpoint",
    }


def test_bad_checkpoints_get_their_own_messages(tmp_path):
    for name, message in _checkpoint_inputs(tmp_path).items():
        line = _refused(["eval", "maze2d", "-m", "7", "-l", "5", "--method", "anl", "--checkpoint", name, "-n", "2"],
                        tmp_path)
        assert message in line, (name, line)


def test_options_that_do_not_apply_to_the_method_are_refused(tmp_path):
    save_checkpoint(tmp_path / "policy.pt", {"size": 7, "episode_length": 5, "model": _policy_state()})
    for args in (["--method", "markov", "--checkpoint", "policy.pt"],
                 ["--method", "optimal", "--checkpoint", "policy.pt"],
                 ["--method", "markov", "--lookahead", "2"]):
        _refused(["eval", "maze2d", "-m", "7", "-l", "5", "-n", "2", *args], tmp_path)


# ---------------------------------------------------------------------- output paths


def _read_only_file(folder: Path) -> Path:
    path = folder / "locked.npy"
    path.write_bytes(b"keep me")
    path.chmod(0o444)
    return path


UNWRITABLE = "/proc/anl-out"  # a folder no one, root included, can create files in


@pytest.mark.parametrize("args", [
    ["mazes", "maze2d", "-n", "2", "-o", f"{UNWRITABLE}.npy"],
    ["mazes", "maze2d", "-n", "2", "-o", "locked.npy"],
    ["mazes", "maze2d", "-n", "2", "-o", "/dev/null"],
    ["mazes", "maze2d", "-n", "2", "-o", "/dev/full"],
    ["mazes", "maze2d", "-n", "2", "-o", "sub"],
    ["mazes", "maze2d", "-n", "2", "-o", "no/such/dir/x.npy"],
    ["table", "maze2d", "-n", "1", "--methods", "markov", "--out", f"{UNWRITABLE}.md"],
    ["table", "maze2d", "-n", "1", "--methods", "markov", "--out", "t.md"],  # t.csv is a directory
    ["table", "maze2d", "-n", "1", "--methods", "markov,markov", "--out", "u.md"],
    ["render", "maze3d", "-o", f"{UNWRITABLE}.png"],
    ["render", "maze3d", "-o", "sub"],
    [*TRAIN, "--steps", "10", "-o", f"{UNWRITABLE}.pt"],
    [*TRAIN, "--steps", "10", "-o", "x.csv"],  # the log would be the checkpoint
    [*TRAIN, "--steps", "10", "-o", "log-is-dir.pt"],  # its log path is a directory
    [*TRAIN, "--steps", "10", "-o", "sub"],
], ids=lambda a: " ".join(a))
def test_outputs_that_cannot_be_written_are_refused_before_any_work(args, tmp_path, no_work):
    (tmp_path / "t.csv").mkdir()
    (tmp_path / "sub").mkdir()
    (tmp_path / "log-is-dir.csv").mkdir()
    locked = _read_only_file(tmp_path)
    _refused(args, tmp_path)
    assert locked.read_bytes() == b"keep me"
    assert Path("/dev/null").is_char_device() and Path("/dev/full").is_char_device()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_folder_is_refused(tmp_path, no_work):
    locked = tmp_path / "ro"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        for args in (["mazes", "maze2d", "-o", "ro/x.npy"], ["table", "maze2d", "--methods", "markov", "--out", "ro/t.md"],
                     ["render", "maze3d", "-o", "ro/x.png"], [*TRAIN, "--steps", "10", "-o", "ro/x.pt"]):
            _refused(args, tmp_path)
    finally:
        locked.chmod(0o755)


def test_train_default_output_is_in_the_current_directory_and_never_a_shipped_checkpoint(tmp_path, no_work):
    from anl_ti.models.checkpoint import CHECKPOINT_DIR

    before = {path: path.stat().st_mtime_ns for path in CHECKPOINT_DIR.iterdir()}
    shipped = ["train", "maze2d", "-m", "7", "-l", "15", "-j", "1", "--steps", "10"]
    maze3d = ["train", "maze3d", "--landmarks", "5", "--steps", "10"]
    for args in ([*TRAIN, "--steps", "10"], shipped, [*shipped, "--resume"], maze3d):  # run from the shipped folder
        line = _refused(args, CHECKPOINT_DIR)
        assert "shipped checkpoints folder" in line and "-o" in line
    assert {path: path.stat().st_mtime_ns for path in CHECKPOINT_DIR.iterdir()} == before
    # Elsewhere the default is in the current directory: a resume looks for it there.
    line = _refused([*TRAIN, "--steps", "10", "--resume"], tmp_path)
    assert "maze2d-m7-l5.pt: no such checkpoint" in line


def _spent_checkpoint(path: Path, steps: int) -> None:
    policy = Policy2D(7, 5)
    save_checkpoint(path, {
        "env": "maze2d", "architecture": "policy2d", "size": 7, "episode_length": 5, "model": _policy_state(),
        "training": {"steps": steps, "seconds": 1.0, "best_validation_acc": 0.5},
        "latest": {"model": _policy_state(), "optimizer": adam_state_to_save(new_adam_state(policy)),
                   "steps": steps, "seconds": 1.0, "imitated": False},
    })


def test_a_resume_whose_budget_is_spent_is_refused_and_claims_no_file(tmp_path, no_work):
    _spent_checkpoint(tmp_path / "spent.pt", 1000)
    stored = (tmp_path / "spent.pt").read_bytes()
    line = _refused([*TRAIN, "--steps", "500", "-o", "spent.pt", "--resume"], tmp_path)
    assert "budget" in line and "1000 steps" in line
    assert (tmp_path / "spent.pt").read_bytes() == stored


# --------------------------------------------------------------------- JSON and lines


def _strict_json(text: str):
    def refuse(constant):
        raise ValueError(f"{constant} is not JSON")

    return json.loads(text, parse_constant=refuse)


def test_json_has_null_for_a_figure_that_does_not_exist_and_the_line_prints_a_dash():
    runner = CliRunner()
    args = ["eval", "maze2d", "-m", "7", "-l", "1", "--method", "markov", "-n", "5"]  # never certain after 1 step
    record = _strict_json(runner.invoke(main, [*args, "--json"]).stdout)
    assert record["acc"] == 0.0 and record["mean_steps"] is None
    line = runner.invoke(main, args).stdout
    assert " steps=- " in line and "nan" not in line
    assert limits.to_json({"a": float("nan"), "b": [float("inf"), 1.0]}) == '{"a": null, "b": [null, 1.0]}'


def test_the_table_writes_its_markdown_and_csv_together(tmp_path):
    from anl_ti.fileio import write_together

    (tmp_path / "b.csv").mkdir()  # the second rename would fail: neither file may appear
    with pytest.raises(AnlError):
        write_together([(tmp_path / "a.md", b"table"), (tmp_path / "b.csv", b"csv")])
    assert _files(tmp_path) == {Path("b.csv")}
    write_together([(tmp_path / "a.md", b"table"), (tmp_path / "a.csv", b"csv")])
    assert (tmp_path / "a.md").read_bytes() == b"table" and (tmp_path / "a.csv").read_bytes() == b"csv"


# ------------------------------------------------------------------ semantics fixed


def test_optimal_ceiling_counts_only_the_poses_the_episodes_can_start_from(tmp_path):
    """A dead end walled off into a pocket: its 4 poses see depth 1 everywhere and can never be told apart,
    but no episode starts there, so they must not pull the ceiling below the accuracy."""
    design = load_test_set(7).designs[0].copy()
    design[1, 2] = 1  # closes the dead end (1, 1): a pocket of one cell
    assert reachable_cells(design[None], np.array([[1, 1]])).sum() == 1
    starts = np.array([(r, c, o) for r, c in np.argwhere(design == 0) if (r, c) != (1, 1) for o in range(4)])
    save_maze_set(MazeSet(np.repeat(design[None], len(starts), axis=0), starts), tmp_path / "pocket.npy")
    result = CliRunner().invoke(main, ["eval", "maze2d", "-m", "7", "-l", "15", "--method", "optimal", "--mazes",
                                       str(tmp_path / "pocket.npy"), "-n", str(len(starts)), "--json"])
    record = _strict_json(result.stdout)
    assert record["acc"] == 1.0 and record["ceiling"] == pytest.approx(1.0)


def test_reachable_cells_follow_the_free_cells():
    design = np.ones((5, 7), dtype=np.uint8)
    design[1, 1:4] = 0
    design[3, 1:6] = 0
    design[2, 5] = 0
    reach = reachable_cells(np.stack([design, design]), np.array([[1, 1], [3, 1]]))
    assert reach[0].sum() == 3 and reach[1].sum() == 6 and not (reach & (design == 1)).any()


def test_a_pool_whose_every_start_is_held_out_fails_instead_of_looping():
    rng = np.random.default_rng(0)
    design = load_test_set(7).designs[0]
    starts = [(r, c, o) for r, c in np.argwhere(design == 0) for o in range(4)]
    held = HeldOut(frozenset({design.tobytes()}), frozenset((design.tobytes(), s) for s in starts))
    pool = TrainingMazes(7, 20, held, rng)  # the one fully held design is skipped, others fill the pool
    assert not any(np.array_equal(d, design) for d in pool.designs)
    from anl_ti.maze import random_design
    every = {random_design(5, g, np.random.default_rng(s)).tobytes() for g in ("eller", "kruskal") for s in range(50)}
    all_pairs = frozenset((d, (r, c, o)) for d in every for r, c in np.argwhere(np.frombuffer(d, np.uint8).reshape(5, 5) == 0)
                          for o in range(4))
    with pytest.raises(AnlError, match="no training design"):
        TrainingMazes(5, 2, HeldOut(frozenset(), all_pairs), rng)


# ------------------------------------------------------------------ full device, closed pipe


def _anl(args, **kwargs):
    return subprocess.Popen([sys.executable, "-c", "from cli import main; main()", *args], cwd=REPO,
                            stderr=subprocess.PIPE, **kwargs)


def test_a_full_device_is_one_line():
    with open("/dev/full", "w") as full:
        process = _anl(["mazes", "--help"], stdout=full)
        _, stderr = process.communicate(timeout=SUBPROCESS_TIMEOUT_S)
    lines = stderr.decode().splitlines()
    assert process.returncode == 2 and len(lines) == 1 and "No space left on device" in lines[0], lines


def test_a_closed_pipe_ends_silently():
    process = _anl(["eval", "--help"], stdout=subprocess.PIPE)
    process.stdout.close()  # before the command writes
    _, stderr = process.communicate(timeout=SUBPROCESS_TIMEOUT_S)
    assert stderr == b"" and process.returncode in (0, 1)


# ------------------------------------------------------------ training runs that fail or stop


def _config(path: Path, **changes):
    from anl_ti.train.a3c import TrainConfig

    return TrainConfig(**{"size": 7, "episode_length": 5, "output": str(path), "workers": 1, "envs_per_worker": 4,
                          "steps": 5000, "validation_episodes": 10, **changes})


def test_a_run_that_fails_before_saving_leaves_no_file(tmp_path, monkeypatch):
    import anl_ti.train.a3c as a3c

    def die(*args, **kwargs):
        raise AnlError("worker 0 died: ValueError")

    monkeypatch.setattr(a3c, "_workers_phase", die)
    with pytest.raises(AnlError, match="died"):
        a3c.train(_config(tmp_path / "failed.pt"))
    assert list(tmp_path.iterdir()) == []  # neither the checkpoint nor a header-only log


def test_an_interrupted_resume_prints_what_it_stores_and_which_set_measured_it(tmp_path, monkeypatch):
    import anl_ti.train.a3c as a3c

    def interrupted(run, validate, report, phase):
        run.steps, run.rate = run.steps + 100, 250.0
        raise KeyboardInterrupt

    monkeypatch.setattr(a3c, "_workers_phase", interrupted)
    path = tmp_path / "resumed.pt"
    _spent_checkpoint(path, 1000)
    result = a3c.train(_config(path, resume=True))
    stored = torch.load(path, weights_only=True)["training"]
    assert result.steps == stored["steps"] == 1100 and result.steps_per_second == 250.0
    assert result.best_validation_acc == stored["best_validation_acc"]  # re-measured on this run's set, and stored
    assert result.best_validation_episodes == stored["best_validation_episodes"] == 10
    log = path.with_suffix(".csv").read_text().splitlines()
    assert log == [",".join(a3c.csv_fields(a3c.env_spec("maze2d")))]  # written with the checkpoint, no row: no validation ran


def test_an_interrupt_before_any_step_reports_no_rate_and_no_best(tmp_path, monkeypatch):
    import anl_ti.train.a3c as a3c

    def interrupted(run, validate, report, phase):
        raise KeyboardInterrupt

    monkeypatch.setattr(a3c, "_workers_phase", interrupted)
    result = a3c.train(_config(tmp_path / "stopped.pt"))
    assert result.steps == 0 and result.steps_per_second is None and result.best_validation_acc is None
    record = _strict_json(limits.to_json(result.__dict__))
    assert record["best_validation_acc"] is None and record["steps_per_second"] is None


# ------------------------------------------------------------- second pass (issue 29)

TRANSFER = ["transfer", "maze3d-to-office"]
FINE_TUNE = [*TRANSFER, "--fine-tune", "0.1"]


@pytest.mark.parametrize("args, named", [
    ([*FINE_TUNE, "--envs", "1000000000"], "needs about"),  # ran ~100 s and wrote a 26 MB file
    ([*TRANSFER, "-j", "1"], "-j"),  # was ignored without --fine-tune
    ([*FINE_TUNE, "-o", f"{UNWRITABLE}.pt"], "cannot write"),  # each refused only after 35-50 s of evaluation
    ([*FINE_TUNE, "-o", "no/such/x.pt"], "does not exist"),
    ([*FINE_TUNE, "-o", "same.csv"], ".csv"),
], ids=lambda a: " ".join(a) if isinstance(a, list) else a)
def test_transfer_refuses_before_any_work(args, named, tmp_path, no_work):
    line = _refused(args, tmp_path)
    assert named in line, line


def _maze3d_run(path: Path) -> None:
    """A file that says it is a Maze3D run, with a training state to resume (its weights are never loaded)."""
    save_checkpoint(path, {"env": "maze3d", "architecture": "anl3d-render-lcn", "size": 70, "episode_length": 30,
                           "model": _policy_state(), "latest": {"model": _policy_state(), "steps": 1, "seconds": 1.0}})


@pytest.mark.parametrize("args, named", [
    (["train", "maze3d", "--steps", SEED_TOO_BIG], "--steps"),  # was accepted
    ([*TRAIN, "--steps", "100", "--teacher-minutes", "1"], "--teacher-minutes"),  # were ignored without --teacher
    ([*TRAIN, "--steps", "100", "--teacher-envs", "4"], "--teacher-envs"),
    (["train", "office", "--steps", "100", "-o", "run3d.pt", "--resume"], "a maze3d run"),  # continued as office
    (["train", "maze2d", "--steps", "100", "-o", "run3d.pt", "--resume"], "not anl train maze2d"),
    (["train", "maze3d", "--perception", "learned", "--init-perception", "run3d.pt", "--steps", "100", "-o", "run3d.pt",
      "--resume"], "--init-perception"),  # was ignored on a resume
    (["train", "maze3d", "--init", "run3d.pt", "--steps", "100", "-o", "run3d.pt", "--resume"], "--init"),
], ids=lambda a: " ".join(a) if isinstance(a, list) else a)
def test_train_refuses_options_that_do_not_apply_and_another_envs_run(args, named, tmp_path, no_work):
    _maze3d_run(tmp_path / "run3d.pt")
    line = _refused(args, tmp_path)
    assert named in line, line


def _stub_training(monkeypatch) -> list:
    """`anl train` without the work: a3c.train records each config it is given and returns at once."""
    import anl_ti.train.a3c as a3c

    configs = []

    def trained(config, report):
        configs.append(config)
        return a3c.TrainResult(steps=config.steps, seconds=1.0, steps_per_second=None, steps_per_cpu_second=None,
                               best_validation_acc=None, best_validation_episodes=None, output=config.output)

    monkeypatch.setattr(a3c, "train", trained)
    return configs


def test_reward_flags_choose_what_a_step_pays_and_only_then(tmp_path, monkeypatch):
    configs = _stub_training(monkeypatch)
    for extra, name in (([], "paper.pt"), (["--final-reward"], "final.pt"), (["--true-state-reward"], "true.pt")):
        result = CliRunner().invoke(main, [*TRAIN, "--steps", "100", "-o", str(tmp_path / name), *extra])
        assert result.exit_code == 0, result.output
    assert [config.reward for config in configs] == ["belief-max", "final", "true-state"]
    both = CliRunner().invoke(main, [*TRAIN, "--steps", "100", "-o", str(tmp_path / "both.pt"), "--final-reward",
                                     "--true-state-reward"])
    assert both.exit_code != 0 and both.output.strip().splitlines()[-1].startswith("anl: error: --final-reward")


def test_a_step_budget_below_one_update_is_rounded_up_and_said(tmp_path, monkeypatch):
    import anl_ti.train.a3c as a3c

    _stub_training(monkeypatch)
    update = 1 * 4 * 5  # -j 1, --envs 4, -l 5 (shorter than a rollout)
    args = [*TRAIN, "--steps", "10", "-o", str(tmp_path / "x.pt")]
    result = CliRunner().invoke(main, [*args, "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["steps_budget"] == update
    line = CliRunner().invoke(main, args).stdout
    assert f"steps={update} (--steps 10 rounded up to {update}, every worker's first update)" in line, line
    assert a3c.train_config("maze2d", steps=10_000).steps == 10_000  # a budget of whole updates is kept


def test_the_default_validation_is_no_longer_than_a_short_run():
    from anl_ti.envs.registry import env_spec
    from anl_ti.train.a3c import TrainConfig, train_config

    length, default = env_spec("maze2d").default_episode_length, TrainConfig.validation_episodes
    assert train_config("maze2d", steps=1000).validation_episodes == 1000 // length  # was 500 episodes: 7500 steps
    assert train_config("maze2d", steps=10**6).validation_episodes == default
    assert train_config("maze2d", steps=1000, validation_episodes=300).validation_episodes == 300  # as given
    assert train_config("maze2d", minutes=1.0).validation_episodes == default


@pytest.mark.parametrize("args, named", [
    (["eval", "maze3d", "--method", "optimal"], "--method optimal is for maze2d only"),  # failed after 12-25 s
    (["eval", "office", "--method", "optimal"], "--method optimal is for maze2d only"),
    (["render", "episode", "maze3d", "--method", "optimal", "-o", "x.png"], "--method optimal is for maze2d only"),
    (["eval", "maze2d", "--method", "explore"], "--method explore is for maze3d and office only"),  # ran
], ids=lambda a: " ".join(a) if isinstance(a, list) else a)
def test_a_method_is_refused_at_once_where_it_does_not_run(args, named, tmp_path, no_work):
    line = _refused(args, tmp_path)
    assert named in line, line


def _anl3d_file(path: Path, env: str) -> None:
    save_checkpoint(path, {"env": env, "architecture": "anl3d-render-lcn", "size": 70, "episode_length": 30,
                           "model": _policy_state()})


def test_messages_name_what_is_wrong(tmp_path, no_work):
    _anl3d_file(tmp_path / "office-run.pt", "office")
    save_checkpoint(tmp_path / "maze2d-run.pt", {"env": "maze2d", "architecture": "policy2d", "size": 7,
                                                 "episode_length": 5, "model": _policy_state()})
    save_maze_set(load_test_set(7).subset(2), tmp_path / "small.npy")
    (tmp_path / "logs").mkdir()
    os.mkfifo(tmp_path / "fifo.csv")
    expected = [
        # said "a office anl3d-render-lcn checkpoint, but maze3d runs anl3d-render-lcn"
        (["eval", "maze3d", "--checkpoint", "office-run.pt"], "trained on office, but maze3d runs checkpoints trained "
                                                              "on maze3d only"),
        (["eval", "maze3d", "--checkpoint", "maze2d-run.pt"], "trained on maze2d"),
        # blamed "--perception hog", which was not given; a baseline's --checkpoint is its scan network's file
        (["eval", "maze3d", "--method", "explore", "--checkpoint", "office-run.pt"], "holds no scan perception"),
        (["eval", "maze3d", "--method", "markov", "--mazes", "small.npy"], "7x7, but 19x19 ones are needed"),
        (["plot", "logs", "-o", "x.png"], "is a directory"),  # said "no such training log"
        (["plot", "fifo.csv", "-o", "x.png"], "FIFO"),
        (["plot", "/dev/zero", "-o", "x.png"], "not a regular file"),
        (["table", "office", "--method", "bogus"], "render-lcn; a bare anl is anl:scan"),  # listed maze3d rows
    ]
    for args, named in expected:
        line = _refused(args, tmp_path)
        assert named in line and "was given" not in line, (args, line)
    line = _refused(["table", "office", "--method", "bogus"], tmp_path)
    assert "learned" not in line and "bare METHOD" not in line, line


def test_first_person_results_have_no_mean_steps(monkeypatch):
    """Maze3D beliefs never settle (never certain): its --json has no mean_steps beside acc, Maze2D's has."""
    import anl_ti.evaluate as evaluate

    def evaluated(spec, method, worlds, config, progress=None):
        metrics = {name: 0.5 for name in (*spec.reported_metrics, *dict(spec.figures))}
        return evaluate.EvalResult(episodes=config.episodes, metrics=metrics, mean_steps=float("nan"), seconds=1.0,
                                   steps_per_second=1.0)

    monkeypatch.setattr(evaluate, "evaluate", evaluated)
    for env, has_mean_steps in (("maze3d", False), ("maze2d", True)):
        result = CliRunner().invoke(main, ["eval", env, "--method", "markov", "-n", "2", "-l", "1", "--json"])
        assert result.exit_code == 0, result.output
        assert ("mean_steps" in _strict_json(result.stdout)) == has_mean_steps, (env, result.stdout)


@pytest.mark.parametrize("stop", [signal.SIGTERM, signal.SIGINT], ids=lambda s: s.name)
def test_a_stop_signal_saves_the_run_and_names_itself(stop, tmp_path, monkeypatch):
    import anl_ti.train.a3c as a3c

    def stopped(run, validate, report, phase):  # as the watch loop: the handler sets the flag, the poll stops
        run.steps = 100
        signal.raise_signal(stop)
        assert run.stop_requested
        raise KeyboardInterrupt

    monkeypatch.setattr(a3c, "_workers_phase", stopped)
    handlers = {signum: signal.getsignal(signum) for signum in a3c.STOP_SIGNALS}
    result = a3c.train(_config(tmp_path / "stopped.pt"))
    assert result.stopped_by == stop.name and result.steps == 100
    assert torch.load(tmp_path / "stopped.pt", weights_only=True)["latest"]["steps"] == 100
    assert {signum: signal.getsignal(signum) for signum in a3c.STOP_SIGNALS} == handlers


def test_a_stop_during_a_validation_ends_it_and_keeps_the_rows_logged(tmp_path):
    import anl_ti.train.a3c as a3c

    run = a3c._Run(_config(tmp_path / "run.pt"))
    validate = a3c._Validator(run, None)
    validate("a3c", 0.0, 0.0)
    logged = run.log_text
    run.stop_requested = True
    with pytest.raises(KeyboardInterrupt):
        validate("a3c", 0.0, 0.0)
    assert run.log_text == logged and len(logged.splitlines()) == 2  # the header and the first validation's row
    assert len((tmp_path / "run.csv").read_text().splitlines()) == 2


@pytest.mark.parametrize("stop, code", [("SIGTERM", 143), ("SIGINT", 130)])
def test_a_stopped_run_exits_with_the_signals_code_and_one_line(stop, code, tmp_path, monkeypatch):
    import anl_ti.train.a3c as a3c

    def stopped(config, report):
        return a3c.TrainResult(steps=config.steps, seconds=1.0, steps_per_second=None, steps_per_cpu_second=None,
                               best_validation_acc=None, best_validation_episodes=None, output=config.output,
                               stopped_by=stop)

    monkeypatch.setattr(a3c, "train", stopped)
    result = CliRunner().invoke(main, [*TRAIN, "--steps", "100", "-o", str(tmp_path / "x.pt")])
    assert result.exit_code == code
    assert len(result.stdout.splitlines()) == 1 and result.stdout.startswith(f"stopped by {stop}, saved: ")


STOP_SAVE_S = 10  # the bound: a stop saves and exits within it


START_S = 60  # a spawned worker's start, on 2 shared cores


@pytest.mark.slow
def test_sigterm_stops_a_real_run_within_ten_seconds_and_keeps_its_validation_rows(tmp_path):
    command = [sys.executable, "-c", "from cli import main; main()", *TRAIN, "--minutes", "5", "--eval-every", "1",
               "-o", "run.pt", "--json"]
    process = subprocess.Popen(command, cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(REPO)},
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    log = tmp_path / "run.csv"

    def rows() -> list:
        return list(csv.DictReader(log.open())) if log.is_file() else []

    try:
        deadline = time.monotonic() + START_S
        while not any(int(row["steps"]) > 0 for row in rows()) and time.monotonic() < deadline:
            time.sleep(0.2)  # until a validation after the workers' first steps is saved
        validated = len(rows())
        process.send_signal(signal.SIGTERM)
        started = time.monotonic()
        stdout, _ = process.communicate(timeout=STOP_SAVE_S + 5)
        assert time.monotonic() - started < STOP_SAVE_S
    finally:
        process.kill()
    assert process.returncode == 143 and _strict_json(stdout)["stopped_by"] == "SIGTERM", stdout
    assert torch.load(tmp_path / "run.pt", weights_only=True)["latest"]["steps"] > 0
    assert len(rows()) >= validated >= 1
