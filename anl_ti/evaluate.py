"""Evaluation of a localization method on a set of worlds, for any environment kind.

The environment, the perception and filter, and the metrics come from an
`anl_ti.envs.specs.EnvSpec` (docs/architecture.md, "Metrics").
"""
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from anl_ti.envs.registry import TRANSFERS, env_spec, refuse_flags
from anl_ti.envs.specs import EnvSpec
from anl_ti.errors import AnlError
from anl_ti.methods.anl import PolicyAgent
from anl_ti.methods.registry import MethodSpec, build_method, check_method
from anl_ti.perception.known_map import Setting, result_setting
from anl_ti.pipeline import Environment, Method
from anl_ti.runtime import init_taichi

DEFAULT_BATCH = 1000
NOT_SETTLED = -1  # the settling step of an episode whose belief never settled


@dataclass(frozen=True)
class EvalConfig:
    episode_length: int
    episodes: int = 1000
    seed: int = 0
    batch_size: int = DEFAULT_BATCH


@dataclass(frozen=True)
class EvalResult:
    episodes: int
    metrics: dict[str, float]  # the share of episodes of each of the spec's reported metrics, "acc" first
    # Mean first step at which the belief settled (Maze2D: became certain), over the accurate episodes.
    mean_steps: float
    seconds: float
    steps_per_second: float  # environment steps (episodes x L) per wall-clock second
    setting: Setting = Setting.PAPER  # what the method saw through (its perception, a planner's world model)

    @property
    def acc(self) -> float:
        return self.metrics["acc"]

    def as_dict(self) -> dict:
        return {
            "episodes": self.episodes, **self.metrics, "mean_steps": self.mean_steps, "seconds": self.seconds,
            "steps_per_second": self.steps_per_second,
        }


# Told every step of `run_batch`: (env, actions (B,) or None at the reset, observation, belief).
StepObserver = Callable[[Environment, torch.Tensor | None, Any, torch.Tensor], None]


@dataclass(frozen=True)
class BatchResult:
    metrics: dict[str, torch.Tensor]  # (B,) flags and figures by name
    settled_at: torch.Tensor | None  # (B,) each episode's first settled step (NOT_SETTLED: never); None: not asked
    setting: Setting  # the setting of the updater's perception and of the method's own knowledge


@torch.no_grad()
def run_batch(spec: EnvSpec, method: Method, env: Environment, worlds, episode_ids: np.ndarray, seed: int, progress,
              on_step: StepObserver | None = None) -> BatchResult:
    """One batch of episodes; returns the final metrics, each episode's first settled step and the setting.
    `on_step` (e.g. an episode recorder) sees the reset and every step. A trained policy runs with its own
    perception where its model has one (3D), a baseline with the spec's."""
    updater = spec.updater_for(method.policy) if isinstance(method, PolicyAgent) else spec.updater()
    observation = env.reset(worlds=worlds)
    belief = updater.reset(env, observation)
    if on_step is not None:
        on_step(env, None, observation, belief)
    method.begin(env, episode_ids, seed)
    settled = spec.settled
    settled_at = torch.where(settled(belief, updater.peaks(belief)), 0, NOT_SETTLED) if settled else None  # (B,)
    info = {}
    for _ in range(env.config.episode_length):
        actions = method.act(env, observation, belief, info)
        observation, _, info = env.step(actions)
        belief = updater.step(belief, actions, observation, env)
        if on_step is not None:
            on_step(env, actions, observation, belief)
        if settled:
            now = settled(belief, updater.peaks(belief))  # (B,)
            settled_at = torch.where((settled_at < 0) & now, env.step_count, settled_at)
        if progress is not None:
            progress(env.batch_size)
    return BatchResult(spec.measure(env, updater, belief), settled_at, result_setting(updater.setting, method.setting))


def evaluate(
    spec: EnvSpec,
    method: Method,
    worlds,
    config: EvalConfig,
    progress: Callable[[int], None] | None = None,
) -> EvalResult:
    """Run `method` on the first `config.episodes` worlds (one episode each: world and start) of `worlds`.

    Episodes are batched; episode k's randomness depends only on (seed, k),
    so results do not depend on the batch size. `progress` receives the number
    of environment steps done since its last call.
    """
    if not 1 <= config.episodes <= len(worlds):
        raise AnlError(f"episodes must be between 1 and {len(worlds)} (the maze set's size), got {config.episodes}")
    length = config.episode_length
    flags = {name: np.zeros(config.episodes) for name in spec.reported}
    settled_at = np.full(config.episodes, NOT_SETTLED)
    # Compile (or load) the kernels on one episode so that the timing is of the work.
    first = run_batch(spec, method, spec.make_env(worlds.size, length, 1), worlds[:1], np.zeros(1, dtype=np.int64),
                      config.seed, None)
    start = time.perf_counter()
    for begin in range(0, config.episodes, config.batch_size):
        end = min(begin + config.batch_size, config.episodes)
        env = spec.make_env(worlds.size, length, end - begin)
        batch = run_batch(spec, method, env, worlds[begin:end], np.arange(begin, end), config.seed, progress)
        for name, share in flags.items():
            share[begin:end] = batch.metrics[name].numpy()
        if batch.settled_at is not None:
            settled_at[begin:end] = batch.settled_at.numpy()
    seconds = time.perf_counter() - start
    accurate = flags["acc"].astype(bool)
    mean_steps = float(settled_at[accurate].mean()) if accurate.any() and spec.settled else float("nan")
    return EvalResult(
        episodes=config.episodes,
        metrics={name: float(share.mean()) for name, share in flags.items()},
        mean_steps=mean_steps,
        seconds=seconds,
        steps_per_second=config.episodes * length / seconds,
        setting=first.setting,
    )


@dataclass(frozen=True)
class EvalRequest:
    """Everything `anl eval ENV` asks for."""

    env: str
    size: int
    episode_length: int
    method: str
    worlds_file: str | None = None
    episodes: int = 1000
    seed: int = 0
    checkpoint: str | None = None
    # Generalised AML's parameters (--method aml; see MethodSpec).
    lookahead: int | None = None
    greedy: int | None = None
    max_states: int | None = None
    ties: str | None = None
    env_options: tuple = ()  # (name, value) pairs of the env kind's options (Maze3D: landmarks, textures, perception)


def run_eval(request: EvalRequest, progress: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Build the method, load the worlds, evaluate; the result as a flat dict."""
    init_taichi()
    spec = env_spec(request.env, **dict(request.env_options))
    if request.worlds_file is None:
        worlds = spec.test_worlds(request.size)
    else:
        worlds = spec.load_worlds(request.worlds_file, request.size)
    method = build_method(MethodSpec(
        request.method, request.size, request.episode_length, request.checkpoint,
        request.lookahead, request.greedy, request.max_states, request.ties, env=request.env,
        env_options=request.env_options,
    ))
    config = EvalConfig(episode_length=request.episode_length, episodes=request.episodes, seed=request.seed)
    result = evaluate(spec, method, worlds, config, progress)
    # A method may add figures of its own (e.g. the planner's ceiling).
    extra = method.summary() if hasattr(method, "summary") else {}
    # The env kind's options that say which setting ran (not where a model's weights came from).
    shown = {name: value for name, value in request.env_options if not name.endswith("checkpoint")}
    # What the method knew of the map at test time (anl_ti/perception/known_map.py), for the kinds with a choice.
    information = {"setting": str(result.setting)} if spec.first_person else {}
    figures = result.as_dict()
    if spec.settled is None:  # a kind whose beliefs never settle (3D: never certain) has no mean_steps to give
        del figures["mean_steps"]
    return {
        "env": request.env,
        **shown,
        **information,
        "m": request.size,
        "l": request.episode_length,
        "method": request.method,
        **figures,
        **extra,
    }


BASELINE_HINT = "--method markov|aml-fast|aml-slow (through scan, or --perception hog|render|render-lcn)"


def _perception_options(method: str, perception: str | None, checkpoint: str | None,
                        policy_checkpoint: str | None, default: str) -> tuple:
    """(perception, name) pairs of a first-person env: --method anl sees through its checkpoint's perception,
    a baseline through --perception (default `default`), a perception with weights (learned, scan) with those of
    its checkpoint."""
    from anl_ti.models.anl3d import PERCEPTION_MODULES  # the perceptions with weights of their own
    from anl_ti.models.checkpoint import checkpoint_perception, load_perception_model

    if policy_checkpoint is not None:
        trained_through = checkpoint_perception(policy_checkpoint)
        if perception not in (None, trained_through):
            raise AnlError(f"--method anl sees through the perception its checkpoint was trained with "
                           f"({trained_through}): drop --perception {perception}, or pick a baseline")
        perception = trained_through
    perception = perception or default
    if method != "anl" and checkpoint is not None:  # a baseline's --checkpoint: its perception's weights
        if perception not in PERCEPTION_MODULES:
            raise AnlError(f"--checkpoint is for --method anl, or for the weights of --perception "
                           f"{', '.join(PERCEPTION_MODULES)}: --perception {perception} has none")
        load_perception_model(checkpoint, perception)  # a file without that network: refused before any work
    options = (("perception", perception),)
    if perception in PERCEPTION_MODULES:
        options += (("perception_checkpoint", policy_checkpoint or checkpoint),)
    return options


def eval_request(
    env: str, size: int | None, episode_length: int | None, method: str, *, landmarks: int | None = None,
    unseen_textures: bool = False, perception: str | None = None, checkpoint: str | None = None,
    lights: str | None = None, **rest,
) -> EvalRequest:
    """The request `anl eval` makes: the env kind's defaults filled in (its spec's), flags it does not take refused."""
    check_method(method, env)
    kind = env_spec(env)
    if kind.fixed_size and size not in (None, kind.default_size):
        raise AnlError(f"{env} worlds are {kind.default_size}x{kind.default_size}: drop -m")
    flags = {"landmarks": landmarks, "unseen_textures": unseen_textures, "perception": perception, "lights": lights}
    refuse_flags(env, flags, "eval_flags")
    size, episode_length = size or kind.default_size, episode_length or kind.default_episode_length
    if not kind.first_person:
        return EvalRequest(env, size, episode_length, method, checkpoint=checkpoint, **rest)
    from anl_ti.models.checkpoint import check_setting, read_checkpoint

    setting = kind.eval_options(flags)
    policy_checkpoint = None
    if method == "anl":  # the shipped policy of the setting, through --perception (default the kind's)
        shipped = env_spec(env, **dict(setting), perception=perception or kind.default_perception)
        policy_checkpoint = checkpoint or str(shipped.shipped_policy(size, episode_length))
        if checkpoint is None and not Path(policy_checkpoint).is_file():
            raise AnlError(f"{shipped.missing_policy(size, episode_length)}; pass --checkpoint FILE, or {BASELINE_HINT}")
    options = setting + _perception_options(method, perception, checkpoint, policy_checkpoint,
                                            kind.default_perception)
    if policy_checkpoint is not None:  # its env, architecture and setting, before the test worlds are built
        check_setting(read_checkpoint(policy_checkpoint), env_spec(env, **dict(options)), size, episode_length,
                      policy_checkpoint, exact=False)
    return EvalRequest(env, size, episode_length, method, checkpoint=policy_checkpoint, env_options=options,
                       **rest)


def transfer_request(transfer: str, checkpoint: str | None, lights: str | None = None, **rest) -> EvalRequest:
    """`anl transfer maze3d-to-office`: a policy of the source kind (by default its shipped one) evaluated on the
    target, no fine-tuning."""
    from anl_ti.models.checkpoint import read_checkpoint

    if transfer not in TRANSFERS:
        raise AnlError(f"unknown transfer '{transfer}' (choose from {', '.join(TRANSFERS)})")
    source, target = TRANSFERS[transfer].source, TRANSFERS[transfer].target
    path = checkpoint or str(transfer_policy(transfer))
    if checkpoint is None and not Path(path).is_file():
        raise AnlError(f"no {source} checkpoint at {path}; pass --checkpoint FILE (a {source} ANL checkpoint)")
    trained_on = read_checkpoint(path).get("env")
    if trained_on != source:
        raise AnlError(f"{path}: a {trained_on} checkpoint; {transfer} transfers a {source} one")
    return eval_request(target, None, None, "anl", checkpoint=path, lights=lights, **rest)


def transfer_policy(transfer: str, perception: str | None = None) -> Path:
    """The shipped policy `anl transfer NAME` runs unless told: the source kind's of the transfer's options,
    through `perception` (default the source kind's: the paper's setting)."""
    source = TRANSFERS[transfer].source
    perception = perception or env_spec(source).default_perception
    spec = env_spec(source, **dict(TRANSFERS[transfer].source_options), perception=perception)
    return spec.shipped_policy(spec.default_size, spec.default_episode_length)
