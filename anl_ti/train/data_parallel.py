"""Supervised training on every rank of a distributed run, through DistributedDataParallel.

A supervised trainer (the perception's warm start, `anl_ti.train.perception_warmup`,
or any other) gives `train_supervised` its model and `make_round`: given the
replica (the model wrapped in DDP, whose backward all-reduces the gradients, so
one optimizer step leaves the weights equal on every rank), it returns the round:
a function that draws this rank's batch, computes the loss through the replica
and steps an optimizer over the replica's parameters. The engine runs the rounds
in step on every rank until the budget is spent on any rank or any rank was
signalled, checks after each round that the weights agree, and reports.
docs/distributed.md shows a trainer written for it.
"""
import time
from typing import Callable

import torch
from torch.nn.parallel import DistributedDataParallel

from anl_ti.errors import AnlError
from anl_ti.train.ranks import Lockstep, RankGroup


class Replica(DistributedDataParallel):
    """DDP that passes attribute reads on to the model, so that code written for the model (a perception
    reading `model.fc` or `model.sharpness`) takes the replica unchanged."""

    def __getattr__(self, name):
        try:
            return super().__getattr__(name)
        except AttributeError:
            return getattr(self.module, name)


def replica(model: torch.nn.Module, group: RankGroup) -> Replica:
    """`model` wrapped for `group`; DDP's construction gives every rank rank 0's weights. A model on the
    CPU is all-reduced over gloo also where the group's backend is NCCL (which takes GPU tensors only)."""
    if next(model.parameters()).device.type == "cpu":
        return Replica(model, process_group=group.cpu_process_group)
    return Replica(model, device_ids=[group.device.index])


def train_supervised(
    model: torch.nn.Module, make_round: Callable[[Replica], Callable[[], dict]], group: RankGroup,
    minutes: float | None = None, rounds: int | None = None, report: Callable[[dict], None] | None = None,
) -> dict:
    """Run the rounds of `make_round(replica)` on every rank until `minutes` or `rounds` is spent; a round
    returns its figures (numbers), which are averaged over the ranks and given to `report` after every
    round (on every rank). Returns the rounds, the seconds and the last round's averaged figures."""
    if minutes is None and rounds is None:
        raise AnlError("give the supervised training a budget: minutes or rounds")
    train_round = make_round(replica(model, group))
    lockstep = Lockstep(group, model)
    start = time.perf_counter()
    done_rounds, figures = 0, {}
    while True:
        own = train_round()
        done_rounds += 1
        seconds = time.perf_counter() - start
        done = (rounds is not None and done_rounds >= rounds) or (minutes is not None and seconds >= minutes * 60.0)
        names = sorted(own)
        summed, stop = lockstep.agree([float(own[name]) for name in names], done)
        figures = {"round": done_rounds, "seconds": seconds,
                   **{name: total / group.world_size for name, total in zip(names, summed)}}
        if report is not None:
            report(figures)
        if stop:
            return {"rounds": done_rounds, "seconds": time.perf_counter() - start, **figures}
