"""The processes of a distributed run (torch.distributed): joining, the collectives, and knowing who died.

A rank joins through a TCPStore (torchrun's agent hosts it, or rank 0 when the
processes are started by hand) and a process group: gloo on the CPU, NCCL where
CUDA is asked for (`--device cuda`; the rollouts and the model stay on the CPU,
only the all-reduce goes through the GPU). A daemon thread beats a counter in
the store every second and, on rank 0, prints the progress; when a collective
fails (a peer's socket closed, or nothing arrived within the time-out) the
ranks whose counters stopped are named in one line (`RankLost`), so a run with
a dead rank ends instead of hanging. SIGTERM and SIGINT only set a flag, which
the ranks agree on after each round (`Lockstep`), so that a signal to any rank
saves and stops them all.
"""
import os
import signal
import threading
import time
from dataclasses import dataclass
from datetime import timedelta
from typing import Callable

import torch
import torch.distributed as dist

from anl_ti.errors import AnlError
from anl_ti.limits import RANK_TIMEOUT_DEFAULT_S

BACKENDS = {"cpu": "gloo", "cuda": "nccl"}
BEAT_SECONDS = 1.0
STALE_BEATS = 3  # after a failed collective, a rank whose counter did not move for this many beats is dead
PROGRESS_SECONDS = 20.0  # rank 0 reports at least this often, whatever the main thread is doing
BEAT_KEY = "anl-ti/beat/"
TORCHRUN_VARIABLES = ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")


class RankLost(AnlError):
    """A peer died or stopped answering. `speaks` is False on every survivor but the lowest, so that the
    run ends with one line."""

    def __init__(self, message: str, speaks: bool = True):
        super().__init__(message)
        self.speaks = speaks


@dataclass(frozen=True)
class RankConfig:
    """How this process joins the run."""

    rank: int
    world_size: int
    master_addr: str
    master_port: int
    local_rank: int = 0
    agent_store: bool = False  # torchrun's agent hosts the store (every rank a client)
    device: str = "cpu"
    timeout_s: float = RANK_TIMEOUT_DEFAULT_S

    @property
    def backend(self) -> str:
        return BACKENDS[self.device]


def rank_from_env(device: str = "cpu", timeout_s: float = RANK_TIMEOUT_DEFAULT_S) -> RankConfig:
    """The RankConfig torchrun describes in the environment of each process it starts."""
    missing = [name for name in TORCHRUN_VARIABLES if name not in os.environ]
    if missing:
        raise AnlError(f"run this under torchrun (no {', '.join(missing)} in the environment), e.g. "
                       "torchrun --standalone --nproc-per-node 2 -m anl_ti.train.distributed maze2d --steps 40000")
    if device not in BACKENDS:
        raise AnlError(f"unknown device '{device}' (choose from {', '.join(BACKENDS)})")
    return RankConfig(
        rank=int(os.environ["RANK"]), world_size=int(os.environ["WORLD_SIZE"]),
        master_addr=os.environ["MASTER_ADDR"], master_port=int(os.environ["MASTER_PORT"]),
        local_rank=int(os.environ["LOCAL_RANK"]),
        agent_store=os.environ.get("TORCHELASTIC_USE_AGENT_STORE") == str(True), device=device, timeout_s=timeout_s,
    )


class RankGroup:
    """This process's membership of the run: the store, the process group, the heartbeat and stop flag.
    Use as a context manager; every collective goes through it, so that a failure names the lost rank."""

    def __init__(self, config: RankConfig):
        self.config = config
        self.rank, self.world_size = config.rank, config.world_size
        self.stop_requested = False
        self.progress: Callable[[], None] | None = None  # rank 0's report, called from the heartbeat thread
        self.cpu_process_group = None  # for CPU tensors under NCCL (DDP of a CPU model): a gloo group of all ranks
        self._closing = threading.Event()
        self._thread = None
        self._previous_handlers = {}
        if config.device == "cuda":
            if not torch.cuda.is_available():
                raise AnlError("--device cuda: this machine has no CUDA device (use --device cpu)")
            torch.cuda.set_device(config.local_rank)
            self.device = torch.device("cuda", config.local_rank)
        else:
            self.device = torch.device("cpu")

    def __enter__(self) -> "RankGroup":
        config = self.config
        timeout = timedelta(seconds=config.timeout_s)
        try:
            self.store = dist.TCPStore(config.master_addr, config.master_port, config.world_size,
                                       is_master=config.rank == 0 and not config.agent_store, timeout=timeout)
            dist.init_process_group(config.backend, store=self.store, rank=config.rank, world_size=config.world_size,
                                    timeout=timeout)
        except (RuntimeError, OSError) as exc:  # the rendezvous did not complete
            raise AnlError(f"rank {config.rank}: could not join the run at {config.master_addr}:{config.master_port} "
                           f"({_first_line(exc)})") from None
        if config.backend != BACKENDS["cpu"]:
            self.cpu_process_group = dist.new_group(backend=BACKENDS["cpu"])
        self.store.add(self._beat_key(self.rank), 0)
        for signum in (signal.SIGTERM, signal.SIGINT):
            self._previous_handlers[signum] = signal.signal(signum, self._request_stop)
        self._thread = threading.Thread(target=self._beat, name="anl-ti heartbeat", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc_info) -> None:
        self._closing.set()
        if self._thread is not None:
            self._thread.join()
        for signum, handler in self._previous_handlers.items():
            signal.signal(signum, handler)
        if dist.is_initialized():
            dist.destroy_process_group()

    def _request_stop(self, signum, frame) -> None:
        self.stop_requested = True

    def _beat_key(self, rank: int) -> str:
        return f"{BEAT_KEY}{rank}"

    def _beat(self) -> None:
        next_report = time.monotonic() + PROGRESS_SECONDS
        while not self._closing.wait(BEAT_SECONDS):
            try:
                self.store.add(self._beat_key(self.rank), 1)
            except (RuntimeError, OSError):  # the store is gone; the next collective names who went
                return
            if self.progress is not None and time.monotonic() >= next_report:
                try:
                    self.progress()
                except OSError:  # a closed stderr must not stop the heartbeat, or the peers take this rank for dead
                    self.progress = None
                next_report = time.monotonic() + PROGRESS_SECONDS

    def _beats(self) -> list[int]:
        return [self.store.add(self._beat_key(rank), 0) for rank in range(self.world_size)]

    def lost(self, error: Exception) -> RankLost:
        """What a failed collective means: the ranks whose heartbeat stopped, named in one line."""
        where = f"{self.config.master_addr}:{self.config.master_port}"
        try:
            before = self._beats()
            time.sleep(STALE_BEATS * BEAT_SECONDS)
            after = self._beats()
        except (RuntimeError, OSError):
            host = "the torchrun agent of node 0" if self.config.agent_store else "rank 0"
            return RankLost(f"{host} stopped answering (the run's store at {where}, which it holds, is gone), "
                            "so the run stopped")
        dead = [rank for rank in range(self.world_size) if rank != self.rank and after[rank] == before[rank]]
        if not dead:
            return RankLost(f"rank {self.rank}: a collective failed while every rank is alive "
                            f"({_first_line(error)}); if rank 0 validates longer than --rank-timeout "
                            f"{self.config.timeout_s:g} s, raise it")
        alive = [rank for rank in range(self.world_size) if rank not in dead]
        names = ", ".join(str(rank) for rank in dead)
        return RankLost(f"rank{'s' if len(dead) > 1 else ''} {names} of {self.world_size} stopped answering "
                        f"(no heartbeat for {STALE_BEATS * BEAT_SECONDS:g} s), so the run stopped",
                        speaks=self.rank == min(alive))

    def all_reduce(self, tensor: torch.Tensor, op=dist.ReduceOp.SUM) -> torch.Tensor:
        """All-reduce a CPU tensor in place (through the GPU with NCCL); a failure raises RankLost."""
        on_device = tensor if self.device.type == "cpu" else tensor.to(self.device)
        try:
            dist.all_reduce(on_device, op=op)
        except RuntimeError as exc:
            raise self.lost(exc) from None
        if on_device is not tensor:
            tensor.copy_(on_device)
        return tensor

    def broadcast(self, tensors: list[torch.Tensor]) -> None:
        """Give every rank rank 0's values of `tensors` (CPU, in place), as one flat message."""
        flat = torch.cat([tensor.detach().reshape(-1).to(torch.float64) for tensor in tensors])
        on_device = flat if self.device.type == "cpu" else flat.to(self.device)
        try:
            dist.broadcast(on_device, src=0)
        except RuntimeError as exc:
            raise self.lost(exc) from None
        flat = on_device.cpu()
        offset = 0
        with torch.no_grad():
            for tensor in tensors:
                count = tensor.numel()
                tensor.copy_(flat[offset:offset + count].view_as(tensor).to(tensor.dtype))
                offset += count

    def barrier(self) -> None:
        self.all_reduce(torch.zeros(1))


def _first_line(error: Exception) -> str:
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__


class GradientAverage:
    """Averages a model's gradients over the ranks with one flat all-reduce, and times it."""

    def __init__(self, group: RankGroup):
        self.group = group
        self.updates = 0
        self.bytes = 0  # of one update's message
        self.seconds = 0.0  # all updates', waiting for the slowest rank included

    def __call__(self, model: torch.nn.Module) -> None:
        parameters = [parameter for parameter in model.parameters() if parameter.requires_grad]
        flat = torch.cat([(p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1) for p in parameters])
        start = time.perf_counter()
        self.group.all_reduce(flat)
        self.seconds += time.perf_counter() - start
        self.updates += 1
        self.bytes = flat.numel() * flat.element_size()
        flat /= self.group.world_size
        offset = 0
        for parameter in parameters:
            count = parameter.numel()
            parameter.grad = flat[offset:offset + count].view_as(parameter)
            offset += count


class AveragingOptimizer:
    """An optimizer whose step averages the gradients over the ranks first, for loops that take their own
    steps (imitation)."""

    def __init__(self, optimizer: torch.optim.Optimizer, model: torch.nn.Module, average: GradientAverage):
        self.optimizer, self.model, self.average = optimizer, model, average

    def zero_grad(self) -> None:
        self.optimizer.zero_grad()

    def step(self) -> None:
        self.average(self.model)
        self.optimizer.step()


def fingerprint(model: torch.nn.Module) -> float:
    """A sum over every weight: equal on every rank while their weights are."""
    with torch.no_grad():
        return float(sum(parameter.double().sum() for parameter in model.parameters()))


class Lockstep:
    """Rounds run in step on every rank; after each, `agree` sums the ranks' counts, stops every rank
    where any is done or was signalled, and checks that the weights of `model` are the same everywhere."""

    def __init__(self, group: RankGroup, model: torch.nn.Module):
        self.group, self.model = group, model
        self.rounds = 0

    def agree(self, counts: list[float], done: bool) -> tuple[list[float], bool]:
        """(the counts summed over the ranks, whether to stop)."""
        self.rounds += 1
        summed = self.group.all_reduce(torch.tensor(counts, dtype=torch.float64))
        mark = fingerprint(self.model)
        stop = float(done or self.group.stop_requested)
        largest = self.group.all_reduce(torch.tensor([stop, mark, -mark], dtype=torch.float64), dist.ReduceOp.MAX)
        if largest[1] != -largest[2]:
            raise AnlError(f"rank {self.group.rank}: the ranks' weights differ after round {self.rounds} "
                           f"(sums {-float(largest[2])!r} to {float(largest[1])!r}); the run stopped")
        return summed.tolist(), bool(largest[0])
