"""Synchronous data-parallel training of the ANL models across processes and machines (torch.distributed).

    torchrun --standalone --nproc-per-node P -m anl_ti.train.distributed ENV [the options of anl train]

Every rank (one process: one torch thread, its own Taichi runtime, seed + rank *
SEED_STRIDE) steps its own `--envs` environments with the policy and computes
A3C's loss on them (a3c.run_episode: the n-step advantage actor-critic with
entropy and GAE, a3c.actor_critic_loss); before each optimizer step the ranks
all-reduce their gradients (ranks.GradientAverage), so that the one step every
rank takes alike (a3c.Learner: clipped, Adam) leaves the weights equal, which is
checked after every batch of episodes (ranks.Lockstep). Imitation of a teacher
averages its gradients the same way, and the perception's supervised warm start
runs through DistributedDataParallel (data_parallel.train_supervised).

Rank 0 holds the run as `anl train` does (a3c's run state): the resume from a
checkpoint (with any number of ranks), the validation, the checkpoint `anl eval`
reads and its CSV log with a `ranks` column. A signal to any rank saves and
stops all; a dead rank ends the others with one line naming it (ranks.RankGroup).
docs/distributed.md has the commands, figures and failure modes.
"""
import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

from anl_ti.envs.registry import env_spec
from anl_ti.errors import AnlError
from anl_ti.runtime import init_taichi
from anl_ti.train.a3c import (
    A3C_PHASE, IMITATION_PHASE, SEED_STRIDE, STATS_ACCURATE, STATS_EPISODES, STATS_FIELDS, STATS_SKIPPED, STATS_STEPS,
    WARMUP_PHASE, Learner, TrainConfig, _budget_done, _Run, _Validator, check_config, run_episode,
)
from anl_ti.train.data_parallel import train_supervised
from anl_ti.train.imitation import ImitationConfig, Imitator
from anl_ti.train.ranks import AveragingOptimizer, GradientAverage, Lockstep, RankConfig, RankGroup, RankLost
from anl_ti.train.shared_adam import new_adam_state, shared_adam

# Rank 0's setup: whether it refused the run (then it says why, and the other ranks end quietly).
SETUP_OK, SETUP_REFUSED = 0.0, 1.0


@dataclass(frozen=True)
class DistributedResult:
    steps: int
    seconds: float
    steps_per_second: float | None  # all ranks together, from their first batch on; None before it
    steps_per_cpu_second: float | None  # rank 0's steps over its own CPU time, from its first batch on
    best_validation_acc: float | None
    best_validation_episodes: int | None
    output: str
    ranks: int
    backend: str
    updates: int  # gradient all-reduces of this invocation
    allreduce_bytes: int  # one all-reduce's message
    allreduce_seconds_per_update: float | None  # waiting for the slowest rank included
    skipped_updates: int = 0


class _Trainer:
    """One rank's part of the run; rank 0 also holds the run state (a3c._Run) and its validator."""

    def __init__(self, config: TrainConfig, group: RankGroup, report: Callable[[str, dict], None] | None):
        self.config, self.group, self.report = config, group, report
        self.spec = env_spec(config.env, **dict(config.env_options))
        self.run = self.validate = None
        torch.manual_seed(config.seed)  # every rank builds the same initial weights
        refusal = None
        if group.rank == 0:
            try:
                self._hold_run()
            except AnlError as exc:
                refusal = exc
        setup = torch.tensor([SETUP_REFUSED if refusal is not None else SETUP_OK])
        group.broadcast([setup])
        if setup.item() != SETUP_OK:
            raise refusal if refusal is not None else RankLost("rank 0 refused the run", speaks=False)
        if self.run is not None:
            self.model, self.adam_state = self.run.shared, self.run.adam_state
        else:
            self.model = self.spec.build_policy(config.size, config.episode_length)
            self.adam_state = new_adam_state(self.model)
        # Rank 0's weights, Adam state and progress (a resumed run's) to every rank.
        progress = torch.zeros(4, dtype=torch.float64)
        if self.run is not None:
            progress[:] = torch.tensor([self.run.steps, self.run.seconds, self.run.imitated, self.run.warmed_up])
        adam = [tensor for entry in self.adam_state for tensor in entry.values()]
        group.broadcast([*self.model.state_dict().values(), *adam, progress])
        self.steps, self.seconds = int(progress[0]), float(progress[1])
        self.imitated, self.warmed_up = bool(progress[2]), bool(progress[3])
        self.seed = config.seed + group.rank * SEED_STRIDE
        torch.manual_seed(self.seed)
        self.rng = np.random.default_rng(self.seed)
        self.training = self.spec.training_worlds(config.size, config.pool_size, config.validation_episodes, self.rng)
        self.optimizer = shared_adam(self.model, self.adam_state, config)
        self.average = GradientAverage(group)
        self.lockstep = Lockstep(group, self.model)
        self.rate = None  # steps/s of all ranks in the phase running, from its first round on
        self.cpu_rate = None  # this rank's steps per CPU-second in that phase
        self.skipped = 0
        self.figures = {"phase": "starting", "steps": self.steps, "steps_per_second": None, "train_acc": math.nan,
                        "seconds": self.seconds, "best_validation_acc": self._best()}
        if group.rank == 0 and report is not None:
            group.progress = lambda: report("progress", dict(self.figures))

    def _best(self) -> float:
        """The best validation accuracy so far (rank 0), NaN before any."""
        measured = self.run is not None and self.run.validation_episodes is not None
        return self.run.best_acc if measured else math.nan

    def _hold_run(self) -> None:
        check_config(self.config)
        self.run = _Run(self.config)
        if self.config.resume and _budget_done(self.config, self.run.steps, self.run.seconds):
            raise AnlError(f"{self.config.output}: its run has {self.run.steps} steps and "
                           f"{self.run.seconds / 60:.1f} minutes, the budget given is spent; give a larger --steps "
                           "or --minutes")
        _add_ranks_column(self.run)
        self.validate = _Validator(self.run, self.report, {"ranks": self.group.world_size})
        self.validate.rescore_best()

    # ------------------------------------------------------------------ phases

    def _rounds(self, phase: str, train_round: Callable[[], tuple[int, int, int, int]],
                minutes: float | None = None) -> bool:
        """Run `train_round` (this rank's steps, episodes, accurate episodes and skipped updates) in step
        on every rank until the budget (or `minutes` of this phase) is spent, validating on rank 0 as
        `anl train` does; returns whether a signal stopped it."""
        config, group = self.config, self.group
        start = last_eval = time.perf_counter()
        seconds_before = self.seconds
        first = None  # (time, CPU time, steps) after the first round: the rates leave out the kernels' compilation
        counted = [0.0, 0.0]  # episodes and accurate ones since the last validation, all ranks
        self.figures = {**self.figures, "phase": phase}
        while True:
            steps, episodes, accurate, skipped = train_round()
            now = time.perf_counter()
            # Every rank steps alike, so each knows the run's steps without asking.
            self.steps += steps * group.world_size
            self.seconds = seconds_before + now - start
            done = _budget_done(config, self.steps, self.seconds) or (
                minutes is not None and now - start >= minutes * 60.0)
            (episodes, accurate, skipped), stop = self.lockstep.agree([episodes, accurate, skipped], done)
            self.skipped += int(skipped)
            counted = [counted[0] + episodes, counted[1] + accurate]
            if first is None:
                first = (now, time.process_time(), self.steps)
            elif now > first[0]:
                self.rate = (self.steps - first[2]) / (now - first[0])
                cpu_seconds = time.process_time() - first[1]
                self.cpu_rate = (self.steps - first[2]) / group.world_size / cpu_seconds if cpu_seconds > 0 else None
            train_acc = counted[1] / counted[0] if counted[0] > 0 else math.nan
            self.figures = {**self.figures, "steps": self.steps, "steps_per_second": self.rate,
                            "train_acc": train_acc, "seconds": self.seconds}
            if self.run is not None:
                self.run.steps, self.run.seconds = self.steps, self.seconds
                if stop and group.stop_requested:
                    self.run.save()  # as `anl train` on SIGTERM: saved, not validated
                elif stop or now - last_eval >= config.eval_every_seconds:
                    if stop and phase == IMITATION_PHASE:
                        self.run.imitated = True
                    self._validate(phase, train_acc)
                    counted, last_eval = [0.0, 0.0], time.perf_counter()
            if stop:
                return group.stop_requested

    def _validate(self, phase: str, train_acc: float) -> None:
        self.figures = {**self.figures, "phase": f"{phase}: validating"}
        with torch.random.fork_rng(devices=[]):  # the validation leaves the training's random stream as it was
            self.validate(phase, train_acc, self.rate or 0.0)
        self.figures = {**self.figures, "phase": phase, "best_validation_acc": self._best()}

    def warm_up(self) -> bool:
        """The perception's supervised warm start through DDP (3D, --perception learned)."""
        from anl_ti.train.perception_warmup import WarmupConfig, WarmupRound

        cnn = getattr(self.model, "perception", None)
        if cnn is None:
            raise AnlError(f"--warmup-minutes: a {self.spec.name} {self.spec.architecture} model has no perceptual CNN")
        warmup = WarmupConfig(minutes=self.config.warmup_minutes, seed=self.seed)
        self.figures = {**self.figures, "phase": WARMUP_PHASE}
        seconds_before = self.seconds

        def make_round(replica):
            step = WarmupRound(replica, warmup)
            return lambda: step(self.training.draw(warmup.queries))

        def progress(figures: dict) -> None:
            self.seconds = seconds_before + figures["seconds"]
            self.figures = {**self.figures, "seconds": self.seconds}

        train_supervised(cnn, make_round, self.group, minutes=self.config.warmup_minutes, report=progress)
        self.warmed_up = True
        if self.run is not None:
            self.run.seconds, self.run.warmed_up = self.seconds, True
            if self.group.stop_requested:
                self.run.save()
            else:
                self._validate(WARMUP_PHASE, math.nan)
        return self.group.stop_requested

    def imitate(self) -> bool:
        config = self.config
        imitation = ImitationConfig(rollout_envs=config.teacher_envs, learning_rate=config.learning_rate)
        optimizer = AveragingOptimizer(self.optimizer, self.model, self.average)
        imitator = Imitator(self.spec, self.model, self.model, optimizer, self.training, imitation,
                            config.episode_length, config.gamma, config.value_weight, self.seed, config.teacher)

        def train_round():
            steps, accurate = imitator.round()
            return steps, imitation.rollout_envs, accurate, 0

        stopped = self._rounds(IMITATION_PHASE, train_round, minutes=config.teacher_minutes)
        self.imitated = True
        return stopped

    def a3c(self) -> bool:
        config = self.config
        env = self.spec.make_env(config.size, config.episode_length, config.envs_per_worker)
        updater = self.spec.updater_for(self.model)
        learner = Learner(self.model, self.model, self.optimizer, config.max_grad_norm, self.average)
        stats = torch.zeros(1, STATS_FIELDS, dtype=torch.float64)  # this rank's row, a3c's layout

        def train_round():
            before = stats[0].clone()
            run_episode(self.spec, env, updater, self.training.draw(config.envs_per_worker), self.model, learner,
                        config, stats, 0)
            batch = (stats[0] - before).tolist()
            return (int(batch[STATS_STEPS]), batch[STATS_EPISODES], batch[STATS_ACCURATE], batch[STATS_SKIPPED])

        return self._rounds(A3C_PHASE, train_round)

    def train(self) -> DistributedResult:
        config = self.config
        try:
            stopped = False
            if config.warmup_minutes > 0 and not self.warmed_up and self.steps == 0:
                stopped = self.warm_up()
            if not stopped and config.teacher is not None and not self.imitated:
                stopped = self.imitate()
            if not stopped and not _budget_done(config, self.steps, self.seconds):
                self.a3c()
            self.group.barrier()  # every rank is through its last collective before any leaves
        except RankLost:
            if self.run is not None:
                self.run.save()  # the weights of the last whole update, equal on every rank
            raise
        average, best = self.average, self._best()
        return DistributedResult(
            steps=self.steps, seconds=self.seconds, steps_per_second=self.rate, steps_per_cpu_second=self.cpu_rate,
            best_validation_acc=None if math.isnan(best) else best,
            best_validation_episodes=self.run.validation_episodes if self.run is not None else None,
            output=config.output, ranks=self.group.world_size, backend=self.group.config.backend,
            updates=average.updates, allreduce_bytes=average.bytes,
            allreduce_seconds_per_update=average.seconds / average.updates if average.updates else None,
            skipped_updates=self.skipped,
        )


def _add_ranks_column(run: _Run) -> None:
    """A log resumed from `anl train` gains the ranks column, empty in its earlier rows."""
    lines = run.log_text.splitlines()
    if lines and "ranks" not in lines[0].split(","):
        run.log_text = "".join(f"{line},\n" if index else f"{line},ranks\n" for index, line in enumerate(lines))


def train_distributed(config: TrainConfig, rank: RankConfig,
                      report: Callable[[str, dict], None] | None = None) -> DistributedResult:
    """This process's rank of the run: join the others, train until the budget (or a signal to any rank)
    is spent, and leave. `report(kind, figures)` gets "progress" at least every PROGRESS_SECONDS and
    "validation" after each validation, on rank 0."""
    init_taichi(num_threads=1)
    torch.set_num_threads(1)  # one core a rank
    with RankGroup(rank) as group:
        return _Trainer(config, group, report).train()


if __name__ == "__main__":  # torchrun ... -m anl_ti.train.distributed: the command line is the CLI's
    from cli import train_distributed_main

    train_distributed_main()
