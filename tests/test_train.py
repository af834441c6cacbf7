"""A3C training through the CLI on tiny budgets: checkpoint, resume, dead workers."""
import csv
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import torch
from click.testing import CliRunner

from anl_ti.errors import AnlError
from anl_ti.train.a3c import TrainConfig, train
from cli import main

pytestmark = pytest.mark.slow  # every test here trains (over 10 s on 2 cores)

TINY = ["-m", "7", "-l", "5", "-j", "1", "--envs", "8", "--validation", "20", "--eval-every", "1"]


def test_tiny_training_writes_a_checkpoint_that_eval_loads_and_resume_continues(tmp_path):
    runner = CliRunner()
    path = tmp_path / "tiny.pt"
    first = runner.invoke(main, ["train", "maze2d", *TINY, "--steps", "300", "-o", str(path), "--json"])
    assert first.exit_code == 0, first.output
    first_figures = json.loads(first.stdout)
    steps = first_figures["steps"]
    assert steps >= 300
    content = torch.load(path, weights_only=True)
    assert content["latest"]["steps"] == steps and content["training"]["steps"] == steps
    # What is printed is what is stored, with the size of the set that measured it.
    assert first_figures["best_validation_acc"] == content["training"]["best_validation_acc"]
    assert first_figures["best_validation_episodes"] == content["training"]["best_validation_episodes"] == 20
    evaluated = runner.invoke(main, ["eval", "maze2d", "-m", "7", "-l", "5", "--method", "anl", "--checkpoint", str(path), "-n", "10"])
    assert evaluated.exit_code == 0, evaluated.output
    again = runner.invoke(main, ["train", "maze2d", *TINY, "--steps", "300", "-o", str(path)])
    assert again.exit_code == 2 and "--resume" in again.stderr
    resumed = runner.invoke(main, ["train", "maze2d", *TINY, "--steps", str(steps + 300), "-o", str(path), "--resume", "--json"])
    assert resumed.exit_code == 0, resumed.output
    assert json.loads(resumed.stdout)["steps"] >= steps + 300
    assert torch.load(path, weights_only=True)["latest"]["steps"] > steps
    log = Path(path).with_suffix(".csv").read_text().splitlines()
    assert log[0].startswith("phase,seconds,steps") and len(log) >= 3
    other_setting = runner.invoke(main, ["train", "maze2d", "-m", "7", "-l", "6", "-j", "1", "--steps", "10", "-o", str(path), "--resume"])
    assert other_setting.exit_code == 2 and "l=5" in other_setting.stderr


def test_a_run_started_from_a_checkpoint_validates_the_start_first(tmp_path):
    runner = CliRunner()
    start = tmp_path / "start.pt"
    first = runner.invoke(main, ["train", "maze2d", *TINY, "--steps", "300", "-o", str(start), "--json"])
    assert first.exit_code == 0, first.output
    started = tmp_path / "started.pt"
    second = runner.invoke(main, ["train", "maze2d", *TINY, "--init", str(start), "--steps", "100", "-o", str(started),
                                  "--json"])
    assert second.exit_code == 0, second.output
    rows = list(csv.DictReader(started.with_suffix(".csv").read_text().splitlines()))
    # The start's weights are the first run's best: the same validation set gives it the same figure.
    assert rows[0]["phase"] == "start" and int(rows[0]["steps"]) == 0
    assert float(rows[0]["validation_acc"]) == json.loads(first.stdout)["best_validation_acc"]
    assert json.loads(second.stdout)["best_validation_acc"] >= float(rows[0]["validation_acc"])


REPO = Path(__file__).resolve().parents[1]


def _worker_pids(parent_pid=None):
    """PIDs of the spawned children (not the resource tracker) of this process or of `parent_pid`."""
    parent_pid = os.getpid() if parent_pid is None else parent_pid
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            parent = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            command = (entry / "cmdline").read_bytes()
        except (OSError, IndexError, ValueError):
            continue
        if parent == parent_pid and b"spawn_main" in command and b"resource_tracker" not in command:
            pids.append(int(entry.name))
    return pids


def test_a_dead_worker_stops_the_run_with_a_clear_message(tmp_path):
    def kill_a_worker():
        deadline = time.time() + 60
        while time.time() < deadline:
            pids = _worker_pids()
            if pids:
                time.sleep(1.0)
                os.kill(pids[0], signal.SIGKILL)
                return
            time.sleep(0.2)

    killer = threading.Thread(target=kill_a_worker)
    killer.start()
    config = TrainConfig(size=7, episode_length=5, output=str(tmp_path / "dead.pt"), workers=2, envs_per_worker=4,
                         minutes=2.0, validation_episodes=10, eval_every_seconds=30)
    started = time.time()
    with pytest.raises(AnlError, match="worker .* died"):
        train(config)
    killer.join()
    assert time.time() - started < 90


def _training_process(path):
    """`anl train` in its own process, returned once its workers have taken steps, with their PIDs."""
    process = subprocess.Popen([sys.executable, "-c", "from cli import main; main()", "train", "maze2d", *TINY,
                                "--minutes", "5", "-o", str(path)], cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    log = path.with_suffix(".csv")
    deadline = time.time() + 90
    while time.time() < deadline and not (log.exists() and any(int(row["steps"]) > 0 for row in csv.DictReader(log.open()))):
        time.sleep(0.2)
    workers = _worker_pids(process.pid)
    assert workers and process.poll() is None
    return process, workers


def _is_worker(pid):
    try:
        return b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:  # it has exited
        return False


def _gone(pids, seconds):
    deadline = time.time() + seconds
    while time.time() < deadline:
        if not any(_is_worker(pid) for pid in pids):
            return True
        time.sleep(0.2)
    return False


def test_sigterm_saves_and_stops_the_workers(tmp_path):
    path = tmp_path / "terminated.pt"
    process, workers = _training_process(path)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 143, stderr.decode()  # 128 + SIGTERM, as a shell reports it
    assert torch.load(path, weights_only=True)["latest"]["steps"] > 0
    assert _gone(workers, 15)


def test_workers_of_a_killed_main_process_exit(tmp_path):
    process, workers = _training_process(tmp_path / "killed.pt")
    process.kill()
    process.communicate(timeout=30)
    assert _gone(workers, 30)
