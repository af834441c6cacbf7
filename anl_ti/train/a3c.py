"""A3C: worker processes share the policy and the optimizer.

The environment, its perception and filter, the policy and the training and
validation worlds come from the env spec that `TrainConfig.env` names
(`anl_ti.envs.specs`). Each worker (spawn context, one torch thread, its own
Taichi runtime) steps a batch of environments, and every
`rollout_steps` steps computes GAE losses on its local copy, clips the
gradient norm and hands the gradients to the shared model for one step of the
shared Adam (whose state tensors live in shared memory, step counts included).
The main process watches the workers, prints progress, evaluates the shared
model on held-out validation mazes, and writes the checkpoint (atomically) on
every improvement, on Ctrl-C and at the end, together with a CSV log beside it
(both renamed into place at once: a run that saved nothing leaves no file).
"""
import copy
import csv
import io
import math
import os
import queue
import signal
import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch
import torch.multiprocessing as mp
import torch.nn.functional as F

from anl_ti.envs.registry import env_spec, refuse_flags
from anl_ti.envs.specs import EnvSpec
from anl_ti.errors import AnlError
from anl_ti.evaluate import EvalConfig, evaluate
from anl_ti.fileio import write_together
from anl_ti.limits import check_memory, check_output_path, eval_bytes, training_bytes
from anl_ti.methods.anl import PolicyAgent
from anl_ti.models.anl3d import FIXED_PERCEPTIONS, LEARNED, SCAN, perception_of
from anl_ti.models.checkpoint import (
    check_setting, checkpoint_bytes, load_perception_model, load_policy, policy_from_state, read_checkpoint,
)
from anl_ti.pipeline import BeliefUpdater, Environment, policy_inputs, push_history, run_policy, start_history
from anl_ti.runtime import init_taichi
from anl_ti.train.imitation import ImitationConfig, Imitator
from anl_ti.train.objectives import BELIEF_MAX_REWARD, FINAL_REWARD, TRUE_STATE_REWARD, take_step, value_loss
from anl_ti.train.shared_adam import adam_state_to_save, hand_gradients, load_adam_state, new_adam_state, shared_adam

A3C_PHASE, IMITATION_PHASE, WARMUP_PHASE = "a3c", "imitation", "warmup"
START_PHASE = "start"  # the validation of a warm-started policy before any training: the best to beat
WARMUP_REPORT_ROUNDS = 10  # a progress report every this many warm-start rounds
SEED_STRIDE = 1_000_003  # worker seeds: seed + rank * stride
STATS_STEPS, STATS_EPISODES, STATS_ACCURATE = 0, 1, 2
# A worker's steps and CPU seconds after its first batch of episodes (which also compiles the kernels).
STATS_TIMED_STEPS, STATS_CPU_SECONDS = 3, 4
STATS_SKIPPED = 5  # updates dropped for a non-finite gradient
STATS_FIELDS = 6
WATCH_INTERVAL_S = 0.5
JOIN_TIMEOUT_S = 5.0  # all workers together, after a stop: a 3D episode outlasts it, so a stop saves within 10 s
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)  # each saves and stops the run between polls


def csv_fields(spec: EnvSpec) -> tuple[str, ...]:
    """The training log's columns: one validation column per reported metric (Maze2D: acc, acc_argmax)."""
    validation = tuple(f"validation_{name}" for name in spec.reported)
    return ("phase", "seconds", "steps", "steps_per_second", "train_acc", *validation, "best_validation_acc")


@dataclass(frozen=True)
class TrainConfig:
    size: int
    episode_length: int
    output: str
    env: str = "maze2d"  # the env spec (anl_ti.envs.specs)
    env_options: tuple = ()  # (name, value) pairs of the env kind's options (Maze3D: landmarks, ...)
    # A file whose perceptual CNN starts the model's (a warm start or another Maze3D checkpoint; 3D only).
    init_perception: str | None = None
    # A policy checkpoint whose best model starts the run's (fine-tuning: e.g. a Maze3D model on the office);
    # its architecture must be the run's, its env the run's or one the run's spec runs (EnvSpec.policy_envs).
    init_policy: str | None = None
    # Minutes of the supervised warm start of the perceptual CNN before A3C (3D only; anl_ti.train.perception_warmup).
    warmup_minutes: float = 0.0
    workers: int = 2
    envs_per_worker: int = 32  # A3C's environments per worker (imitation rolls out teacher_envs)
    rollout_steps: int = 20
    learning_rate: float = 1e-3
    adam_betas: tuple = (0.9, 0.999)
    adam_eps: float = 1e-8
    gamma: float = 0.99
    gae_lambda: float = 1.0
    entropy_weight: float = 0.01
    # What a step pays (anl_ti/train/objectives.py REWARDS): the paper's belief max, the mass at the true
    # state, or only the 1 of an accurate end.
    reward: str = BELIEF_MAX_REWARD
    value_weight: float = 0.5
    max_grad_norm: float = 40.0
    minutes: float | None = None
    steps: int | None = None
    seed: int = 0
    resume: bool = False
    # bfloat16 autocast of the policy's matrix products (AMX on recent Xeons);
    # the loss and the optimizer stay in float32.
    bf16: bool = False
    # A teacher to imitate first (anl_ti.train.teachers): "optimal", the exact planner (Maze2D); "explore",
    # the scripted explore-then-turn strategy, or "aml-slow", AML (Slow) replanning at every step (3D).
    teacher: str | None = None
    teacher_minutes: float = 10.0
    teacher_envs: int = ImitationConfig.rollout_envs  # environments per imitation rollout
    eval_every_seconds: float = 60.0
    validation_episodes: int = 500
    pool_size: int = 4000


@dataclass(frozen=True)
class TrainResult:
    steps: int
    seconds: float
    steps_per_second: float | None  # all workers together, wall clock; None before the workers' first step
    steps_per_cpu_second: float | None  # per worker: its steps over its own CPU time (A3C phase, after warm-up)
    best_validation_acc: float | None  # as stored in the checkpoint; None before any validation
    best_validation_episodes: int | None  # the size of the validation set that measured it
    output: str
    skipped_updates: int = 0  # A3C updates dropped for a non-finite gradient
    stopped_by: str | None = None  # the signal that stopped the run before its budget (SIGINT, SIGTERM)


# --------------------------------------------------------------------- workers


def actor_critic_loss(
    log_probs: torch.Tensor,  # (T, B) of the actions taken
    entropies: torch.Tensor,  # (T, B)
    values: torch.Tensor,  # (T, B)
    rewards: torch.Tensor,  # (T, B)
    bootstrap: torch.Tensor,  # (B,) value after the last step (0 at the episode's end)
    config: TrainConfig,
) -> torch.Tensor:
    """A3C's loss with generalised advantage estimation, summed over time, mean over B."""
    steps = rewards.shape[0]
    returns = bootstrap
    advantage = torch.zeros_like(bootstrap)
    next_value = bootstrap
    policy_loss = torch.zeros(())
    critic_loss = torch.zeros(())
    for t in reversed(range(steps)):
        returns = rewards[t] + config.gamma * returns
        critic_loss = critic_loss + value_loss(values[t], returns)
        delta = rewards[t] + config.gamma * next_value - values[t].detach()
        advantage = advantage * config.gamma * config.gae_lambda + delta
        next_value = values[t].detach()
        policy_loss = policy_loss - (log_probs[t] * advantage).mean() - config.entropy_weight * entropies[t].mean()
    return policy_loss + config.value_weight * critic_loss


class Learner:
    """How a rollout's loss becomes one optimizer step: backward on `local`, the gradients averaged by
    `average` (across the ranks of a distributed run; None in A3C), clipped, handed to `shared` (unless it
    is `local`, as in a distributed rank) and stepped by `optimizer`."""

    def __init__(self, local: torch.nn.Module, shared: torch.nn.Module, optimizer: torch.optim.Optimizer,
                 max_grad_norm: float, average: Callable[[torch.nn.Module], None] | None = None):
        self.local, self.shared, self.optimizer = local, shared, optimizer
        self.max_grad_norm, self.average = max_grad_norm, average

    def pull(self) -> None:
        """Bring the local weights up to the shared ones."""
        if self.local is not self.shared:
            self.local.load_state_dict(self.shared.state_dict())

    def update(self, loss: torch.Tensor) -> bool:
        """One step from `loss`; False where it was dropped for a non-finite gradient."""
        self.optimizer.zero_grad()
        self.local.zero_grad()
        loss.backward()
        if self.average is not None:
            self.average(self.local)
        norm = torch.nn.utils.clip_grad_norm_(self.local.parameters(), self.max_grad_norm)
        # A non-finite gradient would turn every shared weight into NaN: that update is dropped.
        if not torch.isfinite(norm):
            return False
        if self.local is not self.shared:
            hand_gradients(self.local, self.shared)
        self.optimizer.step()
        return True


def run_episode(
    spec: EnvSpec, env: Environment, updater: BeliefUpdater, worlds, local: torch.nn.Module, learner: Learner,
    config: TrainConfig, stats: torch.Tensor, rank: int,
) -> None:
    """One batch of episodes, with an update every `rollout_steps` steps."""
    learner.pull()  # before the reset: a trained perception begins with these weights
    observation = env.reset(worlds=worlds)
    belief = updater.reset(env, observation)
    history = start_history(env.batch_size)  # (B, 5)
    length = config.episode_length
    while env.step_count < length:
        if env.step_count > 0:
            learner.pull()
            # Truncated backpropagation through time: the last rollout's graph is spent, and the per-world
            # part of a trained perception is recomputed with the weights just loaded.
            belief = belief.detach()
            updater.refresh(env)
        log_probs, entropies, values, rewards = [], [], [], []
        # One autocast region for the whole rollout: each weight is cast to bfloat16 once, not once per step.
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=config.bf16):
            for _ in range(min(config.rollout_steps, length - env.step_count)):
                logits, value = run_policy(local, policy_inputs(env, belief, observation, history))
                log_prob_all = F.log_softmax(logits.float(), dim=1)  # (B, 3)
                actions = torch.multinomial(log_prob_all.exp(), 1).squeeze(1)  # (B,)
                log_probs.append(log_prob_all.gather(1, actions.unsqueeze(1)).squeeze(1))
                entropies.append(-(log_prob_all * log_prob_all.exp()).sum(dim=1))
                values.append(value.float().squeeze(1))
                history = push_history(history, actions)
                actions = actions.to(torch.int32)
                observation, belief, reward, accurate = take_step(spec, env, updater, belief, actions, config.reward)
                rewards.append(reward)
            if env.step_count < length:
                with torch.no_grad():
                    bootstrap = run_policy(local, policy_inputs(env, belief, observation, history))[1].squeeze(1).float()
            else:
                bootstrap = torch.zeros(env.batch_size)
        loss = actor_critic_loss(
            torch.stack(log_probs), torch.stack(entropies), torch.stack(values), torch.stack(rewards), bootstrap, config
        )
        if not learner.update(loss):
            stats[rank, STATS_SKIPPED] += 1
        stats[rank, STATS_STEPS] += len(rewards) * env.batch_size
    stats[rank, STATS_EPISODES] += env.batch_size
    stats[rank, STATS_ACCURATE] += int(accurate.sum())


def worker_main(rank, config, shared, adam_state, stats, stop, errors, phase=A3C_PHASE) -> None:
    """One worker of `phase` (A3C, or imitation of the teacher): runs until `stop`
    is set; reports a failure on `errors`."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the main process handles Ctrl-C
    parent = os.getppid()

    def running() -> bool:  # until told to stop, or orphaned by a main process that was killed outright
        return not stop.is_set() and os.getppid() == parent

    try:
        torch.set_num_threads(1)
        init_taichi(num_threads=1)
        seed = config.seed + rank * SEED_STRIDE
        torch.manual_seed(seed)
        rng = np.random.default_rng(seed)
        spec = env_spec(config.env, **dict(config.env_options))
        training = spec.training_worlds(config.size, config.pool_size, config.validation_episodes, rng)
        local = spec.build_policy(config.size, config.episode_length)
        optimizer = shared_adam(shared, adam_state, config)
        if phase == IMITATION_PHASE:
            imitation = ImitationConfig(rollout_envs=config.teacher_envs, learning_rate=config.learning_rate)
            imitator = Imitator(spec, local, shared, optimizer, training, imitation, config.episode_length, config.gamma,
                                config.value_weight, seed, config.teacher)
            while running():
                steps, accurate = imitator.round()
                stats[rank, STATS_STEPS] += steps
                stats[rank, STATS_EPISODES] += imitation.rollout_envs
                stats[rank, STATS_ACCURATE] += accurate
            return
        env = spec.make_env(config.size, config.episode_length, config.envs_per_worker)
        updater = spec.updater_for(local)
        learner = Learner(local, shared, optimizer, config.max_grad_norm)
        warm = False
        while running():
            cpu_start, steps_start = time.process_time(), float(stats[rank, STATS_STEPS])
            run_episode(spec, env, updater, training.draw(config.envs_per_worker), local, learner, config, stats, rank)
            if warm:
                stats[rank, STATS_TIMED_STEPS] += float(stats[rank, STATS_STEPS]) - steps_start
                stats[rank, STATS_CPU_SECONDS] += time.process_time() - cpu_start
            warm = True
    except Exception:  # reported to the main process, which stops the run
        errors.put((rank, traceback.format_exc(limit=4)))
        raise SystemExit(1)


# ----------------------------------------------------------------- main process


class _Run:
    """The state of one training run in the main process."""

    def __init__(self, config: TrainConfig):
        self.config = config
        self.spec = env_spec(config.env, **dict(config.env_options))
        self.shared = self.spec.build_policy(config.size, config.episode_length)
        if config.init_policy is not None and not config.resume:
            start, _ = load_policy(config.init_policy, self.spec, config.size, config.episode_length, exact=True)
            self.shared.load_state_dict(start.state_dict())
        if config.init_perception is not None and not config.resume:
            self._init_perception(config.init_perception)
        self.adam_state = new_adam_state(self.shared)
        self.best_model = None
        self.best_acc = -1.0
        self.best_mean_steps = math.inf
        self.steps = 0
        self.seconds = 0.0
        self.imitated = False
        self.warmed_up = False
        self.skipped_updates = 0  # A3C updates dropped for a non-finite gradient, this invocation
        self.stop_requested = False  # set by SIGINT or SIGTERM
        self.stopped_by = None  # that signal's name
        self.rate = None  # steps/s of the phase running (or last run), once its workers have stepped
        self.validation_episodes = None  # the set that measured best_acc
        self.log_path = Path(config.output).with_suffix(".csv")
        self.log_text = ""  # the CSV log, rewritten beside the checkpoint on every save
        if config.resume:
            self._resume()
        self.shared.share_memory()

    def _init_perception(self, path: str) -> None:
        if getattr(self.shared, "perception", None) is None:
            raise AnlError(f"--init-perception: a {self.spec.name} {self.spec.architecture} model has no perceptual CNN")
        perception = perception_of(self.spec.architecture)
        self.shared.perception.load_state_dict(load_perception_model(path, perception).state_dict())

    def _resume(self) -> None:
        path = self.config.output
        content = read_checkpoint(path)
        check_setting(content, self.spec, self.config.size, self.config.episode_length, path)
        latest = content.get("latest")
        if not isinstance(latest, dict):
            raise AnlError(f"{path}: has no training state to resume from")
        resumed = policy_from_state(latest["model"], self.spec, self.config.size, self.config.episode_length, path)
        self.shared.load_state_dict(resumed.state_dict())
        load_adam_state(self.adam_state, latest["optimizer"])
        self.best_model = content["model"]
        self.log_text = self.log_path.read_text() if self.log_path.is_file() else ""
        self.best_acc = float(content.get("training", {}).get("best_validation_acc", -1.0))
        self.best_mean_steps = float(content.get("training", {}).get("best_validation_mean_steps", math.inf))
        self.steps = int(latest["steps"])
        self.seconds = float(latest["seconds"])
        self.imitated = bool(latest.get("imitated", False))
        self.warmed_up = bool(latest.get("warmed_up", False))

    def save(self) -> None:
        """The checkpoint and its log, both whole or neither."""
        model = self.best_model if self.best_model is not None else self.shared.state_dict()
        checkpoint = checkpoint_bytes({
            "env": self.spec.name,
            "architecture": self.spec.architecture,
            "size": self.config.size,
            "episode_length": self.config.episode_length,
            "model": {k: v.clone() for k, v in model.items()},
            "training": {
                "steps": self.steps, "seconds": self.seconds, "best_validation_acc": self.best_acc,
                "best_validation_mean_steps": self.best_mean_steps, "best_validation_episodes": self.validation_episodes,
                "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self.config).items()},
            },
            "latest": {
                "model": {k: v.clone() for k, v in self.shared.state_dict().items()},
                "optimizer": adam_state_to_save(self.adam_state),
                "steps": self.steps,
                "seconds": self.seconds,
                "imitated": self.imitated,
                "warmed_up": self.warmed_up,
            },
        })
        write_together([(self.config.output, checkpoint), (self.log_path, self.log_text.encode())])


class _Validator:
    """Evaluates the shared policy on held-out mazes, keeps the best, saves, logs, reports; `columns` are
    logged after csv_fields in every row (a distributed run's ranks)."""

    def __init__(self, run: _Run, report, columns: dict | None = None):
        self.run = run
        self.validation = run.spec.validation_worlds(run.config.size, run.config.validation_episodes)
        self.columns = columns or {}
        self.fields = csv_fields(run.spec) + tuple(self.columns)
        self.report = report
        if not run.log_text:
            run.log_text = ",".join(self.fields) + "\n"

    def _log(self, row: dict) -> None:
        line = io.StringIO()
        csv.DictWriter(line, fieldnames=self.fields).writerow(row)
        self.run.log_text += line.getvalue()

    def _score(self, model: torch.nn.Module):
        """`model`'s validation figures; it must be no one else's (the workers keep updating the shared one)."""
        model.eval()
        config = self.run.config
        validation = EvalConfig(config.episode_length, len(self.validation), config.seed)
        return evaluate(self.run.spec, PolicyAgent(model), self.validation, validation, self._stop_if_asked)

    def _stop_if_asked(self, steps: int) -> None:
        """A stop asked during a validation (minutes in 3D) ends it at once; the rows logged before are kept."""
        if self.run.stop_requested:
            raise KeyboardInterrupt

    def rescore_best(self) -> None:
        """On resume, measure the kept best on this run's validation set (its size may differ)."""
        run = self.run
        if run.best_model is not None:
            result = self._score(policy_from_state(run.best_model, run.spec, run.config.size, run.config.episode_length,
                                                   run.config.output))
            run.best_acc, run.best_mean_steps = result.acc, result.mean_steps
            run.validation_episodes = len(self.validation)

    def __call__(self, phase: str, train_acc: float, rate: float) -> None:
        run = self.run
        # The workers go on updating the shared model while it is validated (minutes in 3D): the weights
        # kept as the best are those that were scored.
        snapshot = copy.deepcopy(run.shared)
        result = self._score(snapshot)
        # Ties (a saturated validation set) go to the policy that localises sooner.
        if (result.acc, -result.mean_steps) > (run.best_acc, -run.best_mean_steps):
            run.best_acc, run.best_mean_steps = result.acc, result.mean_steps
            run.best_model = {k: v.clone() for k, v in snapshot.state_dict().items()}
            run.validation_episodes = len(self.validation)
        row = {
            "phase": phase, "seconds": round(run.seconds, 1), "steps": run.steps, "steps_per_second": round(rate, 1),
            "train_acc": round(train_acc, 4),
            **{f"validation_{name}": share for name, share in result.metrics.items()},
            "best_validation_acc": run.best_acc, **self.columns,
        }
        self._log(row)
        run.save()
        if self.report is not None:
            self.report("validation", row)


def _check_workers(processes, errors) -> None:
    for rank, process in enumerate(processes):
        if process.exitcode is not None:
            try:
                failed_rank, trace = errors.get_nowait()
                last_line = trace.strip().splitlines()[-1]
                raise AnlError(f"worker {failed_rank} died: {last_line}")
            except queue.Empty:
                raise AnlError(f"worker {rank} died with exit code {process.exitcode}") from None


def _budget_done(config: TrainConfig, steps: int, seconds: float) -> bool:
    if config.steps is not None and steps >= config.steps:
        return True
    return config.minutes is not None and seconds >= config.minutes * 60.0


def _workers_phase(run: _Run, validate: _Validator, report, phase: str) -> tuple[float, float | None]:
    """Spawn the workers of `phase` and watch them until its budget is spent; returns
    (steps/s of all workers, steps per CPU-second of one worker or None before a timed batch).

    Imitation stops after the teacher's minutes (or the whole budget), A3C at
    the whole budget; the Adam state carries over from one to the other.
    """
    config = run.config
    context = mp.get_context("spawn")
    stats = torch.zeros(config.workers, STATS_FIELDS, dtype=torch.float64).share_memory_()
    stop = context.Event()
    errors = context.Queue()
    processes = [
        context.Process(target=worker_main, args=(rank, config, run.shared, run.adam_state, stats, stop, errors, phase),
                        daemon=True)
        for rank in range(config.workers)
    ]
    start = time.perf_counter()
    steps_before, seconds_before, skipped_before = run.steps, run.seconds, run.skipped_updates
    rate = 0.0
    for process in processes:
        process.start()
    last_eval = time.perf_counter()
    last_counts = stats.sum(dim=0).clone()
    # Throughput counts from the workers' first step, not their start-up.
    first_step_time, first_steps = None, steps_before
    try:
        while True:
            time.sleep(WATCH_INTERVAL_S)
            if run.stop_requested:
                raise KeyboardInterrupt  # here, between polls, rather than from the handler inside a queue's lock
            _check_workers(processes, errors)
            totals = stats.sum(dim=0)
            run.steps = steps_before + int(totals[STATS_STEPS])
            run.skipped_updates = skipped_before + int(totals[STATS_SKIPPED])
            run.seconds = seconds_before + time.perf_counter() - start
            if first_step_time is None and run.steps > steps_before:
                first_step_time, first_steps = time.perf_counter(), run.steps
            if first_step_time is not None and run.steps > first_steps:  # a rate needs two counts
                rate = (run.steps - first_steps) / (time.perf_counter() - first_step_time)
                run.rate = rate
            episodes = totals[STATS_EPISODES] - last_counts[STATS_EPISODES]
            accurate = totals[STATS_ACCURATE] - last_counts[STATS_ACCURATE]
            train_acc = float(accurate / episodes) if episodes > 0 else math.nan
            done = _budget_done(config, run.steps, run.seconds)
            if phase == IMITATION_PHASE:
                done = done or time.perf_counter() - start >= config.teacher_minutes * 60.0
            if report is not None:
                report("progress", {
                    "steps": run.steps, "steps_per_second": rate, "train_acc": train_acc,
                    "seconds": run.seconds, "best_validation_acc": run.best_acc,
                })
            if done or time.perf_counter() - last_eval >= config.eval_every_seconds:
                if done and phase == IMITATION_PHASE:
                    run.imitated = True
                validate(phase, train_acc, rate)
                last_counts = totals.clone()
                last_eval = time.perf_counter()
            if done:
                cpu_seconds = float(totals[STATS_CPU_SECONDS])
                return rate, float(totals[STATS_TIMED_STEPS]) / cpu_seconds if cpu_seconds > 0 else None
    finally:
        stop.set()
        deadline = time.perf_counter() + JOIN_TIMEOUT_S
        for process in processes:
            process.join(max(0.0, deadline - time.perf_counter()))
            if process.is_alive():
                process.terminate()


def _warmup_phase(run: _Run, validate: _Validator, report) -> None:
    """The supervised warm start of the shared model's perceptual CNN, in this process on every core
    the workers would use; its minutes count in the run's time. Validated and saved at its end."""
    from anl_ti.train.perception_warmup import WarmupConfig, warm_up

    config = run.config
    if getattr(run.shared, "perception", None) is None:
        raise AnlError(f"--warmup-minutes: a {run.spec.name} {run.spec.architecture} model has no perceptual CNN")
    training = run.spec.training_worlds(config.size, config.pool_size, config.validation_episodes,
                                        np.random.default_rng(config.seed))
    seconds_before = run.seconds

    def progress(figures: dict) -> None:
        run.seconds = seconds_before + figures["seconds"]
        if run.stop_requested:
            raise KeyboardInterrupt
        if report is not None and figures["round"] % WARMUP_REPORT_ROUNDS == 0:
            report("progress", {"steps": run.steps, "steps_per_second": None, "train_acc": math.nan,
                                "seconds": run.seconds, "best_validation_acc": run.best_acc})

    threads = torch.get_num_threads()
    torch.set_num_threads(config.workers)
    try:
        warm_up(run.shared.perception, WarmupConfig(minutes=config.warmup_minutes, seed=config.seed),
                training.draw, progress)
    finally:
        torch.set_num_threads(threads)
    run.warmed_up = True
    validate(WARMUP_PHASE, math.nan, 0.0)


def check_config(config: TrainConfig) -> None:
    """Refuse a config that cannot run, and an output that cannot be written, before any work."""
    if config.steps is None and config.minutes is None:
        raise AnlError("give a budget: --minutes T or --steps N")
    if config.workers < 1 or config.envs_per_worker < 1 or config.teacher_envs < 1:
        raise AnlError("workers and environments per worker must be positive")
    spec = env_spec(config.env, **dict(config.env_options))  # an unknown env or option fails here, not in the workers
    if config.teacher is not None and config.teacher not in spec.teachers:
        known = f"{config.env} takes {', '.join(spec.teachers)}" if spec.teachers else f"{config.env} takes none"
        raise AnlError(f"unknown teacher '{config.teacher}' here ({known})")
    output = Path(config.output)
    if output.with_suffix(".csv") == output:
        raise AnlError(f"{output}: the log goes beside the checkpoint as .csv; give the checkpoint another suffix (.pt)")
    if output.exists() and not config.resume:
        raise AnlError(f"{output} exists: pass --resume to continue it, or choose another -o")
    check_output_path(output, "checkpoint")
    check_output_path(output.with_suffix(".csv"), "training log")


def check_training_memory(config: TrainConfig) -> None:
    """Refuse a run whose workers or validation would need more than the available memory, the estimate said."""
    check_memory(training_bytes(config.size, config.episode_length, config.workers, config.envs_per_worker),
                 f"training m={config.size} with {config.workers} workers of {config.envs_per_worker} environments")
    check_memory(eval_bytes(config.size, config.episode_length, config.validation_episodes),
                 f"{config.validation_episodes} validation episodes")


def train(config: TrainConfig, report: Callable[[str, dict], None] | None = None) -> TrainResult:
    """Train until the step or time budget is spent (or Ctrl-C, or SIGTERM); returns the figures.

    `report(kind, figures)` is called with kind "progress" every half second and
    "validation" after each evaluation of the shared model.
    """
    check_config(config)
    output = Path(config.output)
    init_taichi()
    torch.set_num_threads(1)  # workers and imitation alike: extra torch threads only spin on 2 shared cores
    run = _Run(config)
    if config.resume and _budget_done(config, run.steps, run.seconds):
        raise AnlError(f"{output}: its run has {run.steps} steps and {run.seconds / 60:.1f} minutes, "
                       "the budget given is spent; give a larger --steps or --minutes")
    cpu_rate = None
    validate = _Validator(run, report)
    validate.rescore_best()

    def request_stop(signum, frame) -> None:  # Ctrl-C and `kill` save and stop the workers, between polls
        run.stop_requested = True
        run.stopped_by = signal.Signals(signum).name

    previous_handlers = {signum: signal.signal(signum, request_stop) for signum in STOP_SIGNALS}
    try:
        if config.init_policy is not None and run.steps == 0 and run.best_model is None:
            validate(START_PHASE, math.nan, 0.0)
        # A warm start opens a run; a run resumed after A3C steps keeps the perception it has.
        if config.warmup_minutes > 0 and not run.warmed_up and run.steps == 0:
            _warmup_phase(run, validate, report)
        if config.teacher is not None and not run.imitated:
            _workers_phase(run, validate, report, IMITATION_PHASE)
        if not _budget_done(config, run.steps, run.seconds):
            _, cpu_rate = _workers_phase(run, validate, report, A3C_PHASE)
    except KeyboardInterrupt:
        run.save()
    finally:
        for signum, handler in previous_handlers.items():
            signal.signal(signum, handler)
    measured = run.validation_episodes is not None
    return TrainResult(
        steps=run.steps, seconds=run.seconds, steps_per_second=run.rate, steps_per_cpu_second=cpu_rate,
        best_validation_acc=run.best_acc if measured else None,
        best_validation_episodes=run.validation_episodes, output=str(output), skipped_updates=run.skipped_updates,
        stopped_by=run.stopped_by,
    )


# `--perception learned` trains its CNN end to end, after a supervised warm start of these minutes unless told.
LEARNED_WARMUP_MINUTES = 40.0


def train_config(env: str, *, landmarks: int | None = None, perception: str | None = None,
                 init_perception: str | None = None, output: str | None = None, lighting: str | None = None,
                 arch: str | None = None, final_reward: bool = False, true_state_reward: bool = False,
                 **given) -> TrainConfig:
    """The TrainConfig `anl train ENV` means: the env kind's defaults (its spec's) for what is None, flags it does
    not take refused, the default output in the current directory, named as the shipped file would be
    (maze2d-mM-lL.pt, maze3d-kK-PERCEPTION.pt, office-PERCEPTION.pt) but never in the shipped folder by default;
    train() refuses to overwrite it without --resume."""
    from anl_ti.models.checkpoint import CHECKPOINT_DIR, checkpoint_perception, shipped_perception_path

    kind = env_spec(env)
    named = output is not None
    base = {"size": kind.default_size, "episode_length": kind.default_episode_length,
            "envs_per_worker": TrainConfig.envs_per_worker, "validation_episodes": TrainConfig.validation_episodes}
    settings = {**base, **dict(kind.train_defaults), **{key: value for key, value in given.items() if value is not None}}
    if given.get("steps") is not None and given.get("minutes") is None:
        settings.pop("minutes", None)  # a step budget alone replaces the default minutes
    if final_reward and true_state_reward:
        raise AnlError("--final-reward pays the end alone, --true-state-reward every step too: give one of them")
    if final_reward:
        settings["reward"] = FINAL_REWARD
    if true_state_reward:
        settings["reward"] = TRUE_STATE_REWARD
    if given.get("init_policy") is not None and given.get("resume"):
        raise AnlError("--init starts a new run from a checkpoint; a resumed run continues its own")
    if given.get("teacher") is None:
        imitation = [flag for flag, key in (("--teacher-minutes", "teacher_minutes"), ("--teacher-envs", "teacher_envs"))
                     if given.get(key) is not None]
        if imitation:
            raise AnlError(f"{' and '.join(imitation)}: for the imitation of --teacher only; give --teacher NAME "
                           "or drop them")
    flags = {"landmarks": landmarks, "perception": perception, "lighting": lighting, "init_perception": init_perception,
             "warmup_minutes": given.get("warmup_minutes"), "arch": arch}
    refuse_flags(env, flags, "train_flags")
    if kind.fixed_size and given.get("size") not in (None, kind.default_size):
        raise AnlError(f"{env} worlds are {kind.default_size} cells wide: drop -m")
    if kind.first_person:
        if init_perception is not None and given.get("resume"):
            raise AnlError("--init-perception starts a new run's perception; a resumed run keeps the one it saved")
        asked = kind.train_options({**flags, "perception": perception or kind.default_perception})  # checked first
        output = output or env_spec(env, **dict(asked)).policy_file(settings["size"], settings["episode_length"])
        _check_resumed_env(env, output, given.get("resume"))
        if perception is None and given.get("resume") and Path(output).is_file():
            perception = checkpoint_perception(output)  # a resumed run keeps what it sees through
        perception = perception or kind.default_perception
        trainable = (SCAN, LEARNED, *FIXED_PERCEPTIONS)
        if perception not in trainable:
            raise AnlError(f"unknown perception '{perception}' (choose from {', '.join(trainable)})")
        options = kind.train_options({**flags, "perception": perception})
        if perception == LEARNED and given.get("teacher") is not None:
            raise AnlError("--teacher trains the policy through a fixed perception; drop it or choose "
                           f"--perception {' or '.join(FIXED_PERCEPTIONS)}")
        if perception == SCAN:
            # The policy sees through the supervised depth-scan network, the shipped one unless told.
            if given.get("warmup_minutes"):
                raise AnlError("--warmup-minutes warm-starts the learned CNN; the scan network is trained by "
                               "anl train-perception")
            if not given.get("resume"):
                init_perception = init_perception or str(shipped_perception_path(SCAN, kind.scan_network))
        elif perception != LEARNED:
            if init_perception is not None or given.get("warmup_minutes"):
                raise AnlError(f"--init-perception and --warmup-minutes warm-start the learned CNN; "
                               f"--perception {perception} has none")
        elif given.get("warmup_minutes") is None:
            # A given CNN replaces the default warm start.
            settings["warmup_minutes"] = 0.0 if init_perception is not None else LEARNED_WARMUP_MINUTES
    else:
        output = output or kind.policy_file(settings["size"], settings["episode_length"])
        _check_resumed_env(env, output, given.get("resume"))
        if arch is None and given.get("resume") and Path(output).is_file():
            arch = read_checkpoint(output).get("architecture")  # a resumed run keeps its architecture
        options = kind.train_options({**flags, "arch": arch})
    if not named and Path(output).resolve().parent == CHECKPOINT_DIR:
        raise AnlError(f"the default -o {output} would be in the shipped checkpoints folder {CHECKPOINT_DIR}; "
                       "name the file with -o to write there")
    if settings.get("steps") is None and settings.get("minutes") is None:
        raise AnlError("give a budget: --minutes T or --steps N")
    if settings.get("steps") is not None:
        settings["steps"] = max(settings["steps"], first_update_steps(settings))
        if given.get("validation_episodes") is None:
            # A validation steps its episodes through the whole length: the default one is no longer than the run.
            longest = max(1, settings["steps"] // settings["episode_length"])
            settings["validation_episodes"] = min(settings["validation_episodes"], longest)
    return TrainConfig(env=env, env_options=options, init_perception=init_perception, output=output, **settings)


def first_update_steps(settings: dict) -> int:
    """The steps of every worker's first update: the fewest a run takes, since a worker counts its steps an
    update at a time (a smaller --steps is rounded up to it)."""
    rollout = min(settings.get("rollout_steps", TrainConfig.rollout_steps), settings["episode_length"])
    return settings.get("workers", TrainConfig.workers) * settings["envs_per_worker"] * rollout


def _check_resumed_env(env: str, output: str, resume: bool) -> None:
    """A resume continues a run of the same env kind (an office run may start from a Maze3D one, never continue it)."""
    if not resume or not Path(output).is_file():
        return
    saved = read_checkpoint(output).get("env")
    if saved != env:
        raise AnlError(f"{output}: a {saved} run, and --resume continues it as it was trained: "
                       f"anl train {saved} --resume, not anl train {env}")
