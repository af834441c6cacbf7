"""Distributed training (anl_ti.train.distributed): 2 ranks on 127.0.0.1, a few updates each.

The ranks are spawned with torch.multiprocessing and join through RankConfig as
torchrun's processes do through the environment; the failure tests launch
`torchrun -m anl_ti.train.distributed` itself. The spawned ranks import this
module, so what only the tests' own process needs is imported inside them.
"""
import csv
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from anl_ti.train.data_parallel import train_supervised
from anl_ti.train.ranks import GradientAverage, RankConfig, RankGroup

REPO = Path(__file__).resolve().parents[1]
TORCHRUN = Path(sys.executable).with_name("torchrun")
RANKS = 2
TINY_OPTIONS = ["-m", "7", "-l", "5", "--envs", "8", "--validation", "20"]


def _tiny(**changes):
    """2 ranks x 8 environments x 5 steps: 80 steps a round, validated at the end only, from a small pool."""
    from anl_ti.train.a3c import TrainConfig

    config = TrainConfig(size=7, episode_length=5, output="unused.pt", workers=RANKS, envs_per_worker=8, steps=400,
                         validation_episodes=20, eval_every_seconds=1e6, seed=3, pool_size=200)
    return replace(config, **changes)


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _spawn(target, *args, ranks=RANKS):
    """Run `target(rank, ranks, port, *args)` in `ranks` spawned processes; a failure in any is raised."""
    mp.start_processes(target, args=(ranks, _free_port(), *args), nprocs=ranks, start_method="spawn")


def _rank(rank, ranks, port) -> RankConfig:
    return RankConfig(rank=rank, world_size=ranks, master_addr="127.0.0.1", master_port=port)


def _updates_rank(rank, ranks, port, results):
    """Three A3C updates on each rank's own environments, the weights compared after every one."""
    from anl_ti.envs.registry import env_spec
    from anl_ti.runtime import init_taichi
    from anl_ti.train.a3c import STATS_FIELDS, Learner, run_episode
    from anl_ti.train.shared_adam import new_adam_state, shared_adam

    init_taichi(num_threads=1)
    torch.set_num_threads(1)
    config = _tiny(rollout_steps=2)  # 5 steps: updates after 2, 4 and 5
    with RankGroup(_rank(rank, ranks, port)) as group:
        spec = env_spec("maze2d")
        torch.manual_seed(rank)  # different initial weights on purpose: DDP-style, rank 0's are given to all
        model = spec.build_policy(config.size, config.episode_length)
        group.broadcast(list(model.state_dict().values()))
        optimizer = shared_adam(model, new_adam_state(model), config)
        average = GradientAverage(group)
        checks = []

        class Checked(Learner):
            def update(self, loss):
                stepped = Learner.update(self, loss)
                flat = torch.nn.utils.parameters_to_vector(model.parameters()).detach()
                gathered = [torch.zeros_like(flat) for _ in range(ranks)]
                dist.all_gather(gathered, flat)
                checks.append((stepped, all(torch.equal(gathered[0], other) for other in gathered)))
                return stepped

        # The gradients the ranks computed before averaging, to show they saw different episodes.
        own_norms = []
        original = average.__call__

        def recording(module):
            own_norms.append(float(torch.nn.utils.parameters_to_vector(
                [p.grad for p in module.parameters() if p.grad is not None]).norm()))
            original(module)

        learner = Checked(model, model, optimizer, config.max_grad_norm, recording)
        torch.manual_seed(1000 + rank)
        training = spec.training_worlds(config.size, config.pool_size, config.validation_episodes,
                                        np.random.default_rng(rank))
        env = spec.make_env(config.size, config.episode_length, config.envs_per_worker)
        stats = torch.zeros(1, STATS_FIELDS, dtype=torch.float64)
        run_episode(spec, env, spec.updater_for(model), training.draw(config.envs_per_worker), model, learner, config,
                    stats, 0)
        norms = [torch.zeros(len(own_norms), dtype=torch.float64) for _ in range(ranks)]
        dist.all_gather(norms, torch.tensor(own_norms, dtype=torch.float64))
        if rank == 0:
            results.put((checks, [n.tolist() for n in norms],
                         average.bytes, average.updates))


def test_ranks_average_their_gradients_so_the_weights_are_equal_after_every_update():
    results = mp.get_context("spawn").SimpleQueue()
    _spawn(_updates_rank, results)
    checks, norms, message_bytes, updates = results.get()
    assert checks == [(True, True)] * 3
    assert norms[0] != norms[1]  # each rank's own gradients differ: they stepped their own episodes
    from anl_ti.envs.registry import env_spec

    parameters = sum(p.numel() for p in env_spec("maze2d").build_policy(7, 5).parameters())
    assert updates == 3 and message_bytes == 4 * parameters


def _train_rank(rank, ranks, port, configs, results):
    """Each config trained in turn by the same processes (one Taichi runtime, its kernels compiled once)."""
    from anl_ti.train.distributed import train_distributed

    for offset, config in enumerate(configs):
        results.put((config.output, rank, train_distributed(config, _rank(rank, ranks, port + offset))))


@pytest.mark.slow
def test_the_same_seed_gives_the_same_weights_the_checkpoint_evaluates_and_resumes_on_one_rank(tmp_path):
    from click.testing import CliRunner

    from anl_ti.train.distributed import train_distributed
    from cli import main

    first, second = (_tiny(output=str(tmp_path / name)) for name in ("first.pt", "second.pt"))
    results = mp.get_context("spawn").SimpleQueue()
    _spawn(_train_rank, [first, second], results)
    trained = {(output, rank): result for output, rank, result in (results.get() for _ in range(2 * RANKS))}
    assert {result.steps for result in trained.values()} == {400}
    assert trained[first.output, 0].updates == 400 // (RANKS * 8 * 5) and trained[first.output, 0].allreduce_bytes > 0
    latest = [torch.load(config.output, weights_only=True)["latest"]["model"] for config in (first, second)]
    assert all(torch.equal(latest[0][name], latest[1][name]) for name in latest[0])
    evaluated = CliRunner().invoke(main, ["eval", "maze2d", "-m", "7", "-l", "5", "--checkpoint", first.output, "-n", "10"])
    assert evaluated.exit_code == 0, evaluated.output
    # Resumed by one rank, here in the tests' process.
    resumed = train_distributed(replace(first, steps=600, resume=True, workers=1), _rank(0, 1, _free_port()))
    assert resumed.steps == 600 and torch.load(first.output, weights_only=True)["latest"]["steps"] == 600
    with open(Path(first.output).with_suffix(".csv")) as log:
        rows = list(csv.DictReader(log))
    assert [row["ranks"] for row in rows] == ["2", "1"] and rows[-1]["steps"] == "600"


def _supervised_rank(rank, ranks, port, results):
    torch.set_num_threads(1)
    with RankGroup(_rank(rank, ranks, port)) as group:
        torch.manual_seed(rank)  # DDP gives every rank rank 0's initial weights
        model = torch.nn.Linear(4, 1)
        data = torch.Generator().manual_seed(rank)

        def make_round(replica):
            optimizer = torch.optim.SGD(replica.parameters(), lr=0.1)

            def train_round():
                inputs = torch.randn(16, 4, generator=data)
                loss = (replica(inputs).squeeze(1) - inputs.sum(dim=1)).pow(2).mean()
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()
                return {"loss": float(loss)}

            return train_round

        figures = train_supervised(model, make_round, group, rounds=5)
        flat = torch.nn.utils.parameters_to_vector(model.parameters()).detach()
        gathered = [torch.zeros_like(flat) for _ in range(ranks)]
        dist.all_gather(gathered, flat)
        if rank == 0:
            results.put((figures["rounds"], all(torch.equal(gathered[0], other) for other in gathered)))


def test_a_supervised_loop_through_ddp_keeps_the_ranks_weights_equal():
    results = mp.get_context("spawn").SimpleQueue()
    _spawn(_supervised_rank, results)
    assert results.get() == (5, True)


def _torchrun(path, *extra):
    """`torchrun` of 2 ranks in its own process, returned with the PIDs of its ranks once they have stepped."""
    process = subprocess.Popen(
        [str(TORCHRUN), "--standalone", "--nproc-per-node", str(RANKS), "-m", "anl_ti.train.distributed", "maze2d",
         *TINY_OPTIONS, "--eval-every", "1", "--minutes", "5", "-o", str(path), *extra],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    log = path.with_suffix(".csv")
    deadline = time.time() + 90
    while time.time() < deadline and not (log.exists() and any(int(row["steps"]) > 0 for row in csv.DictReader(log.open()))):
        time.sleep(0.2)
    ranks = {}
    for entry in Path("/proc").iterdir():
        try:
            environment = (entry / "environ").read_bytes().split(b"\0")
            command = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        if b"anl_ti.train.distributed" in command and str(path).encode() in command:
            for variable in environment:
                if variable.startswith(b"RANK="):
                    ranks[int(variable[5:])] = int(entry.name)
    assert sorted(ranks) == list(range(RANKS)) and process.poll() is None
    return process, ranks


@pytest.mark.slow
def test_a_killed_rank_ends_the_run_with_one_line_naming_it(tmp_path):
    path = tmp_path / "killed.pt"
    process, ranks = _torchrun(path, "--final-reward")  # anl train's flags reach the ranks' config too
    os.kill(ranks[1], signal.SIGKILL)
    killed = time.time()
    _, stderr = process.communicate(timeout=60)
    assert time.time() - killed < 30
    assert process.returncode != 0
    lines = [line for line in stderr.decode().splitlines() if line.startswith("anl: error:")]
    assert lines == ["anl: error: rank 1 of 2 stopped answering (no heartbeat for 3 s), so the run stopped"]
    assert torch.load(path, weights_only=True)["latest"]["steps"] > 0  # rank 0 saved the last whole update


@pytest.mark.slow
def test_sigterm_to_one_rank_saves_and_stops_all(tmp_path):
    path = tmp_path / "terminated.pt"
    process, ranks = _torchrun(path)
    os.kill(ranks[1], signal.SIGTERM)
    stdout, stderr = process.communicate(timeout=60)
    assert process.returncode == 0, stderr.decode()
    assert "ranks=2 (gloo)" in stdout.decode()
    assert torch.load(path, weights_only=True)["latest"]["steps"] > 0


def test_outside_torchrun_it_says_how_to_launch_in_one_line():
    result = subprocess.run([sys.executable, "-m", "anl_ti.train.distributed", "maze2d", "--steps", "10"], cwd=REPO,
                            capture_output=True, text=True)
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr.count("\n") == 1 and "torchrun --standalone --nproc-per-node 2" in result.stderr
