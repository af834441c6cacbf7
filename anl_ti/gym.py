"""Gymnasium adapter: `anl/Maze2D-v0`, `anl/Maze3D-v0` and `anl/Office-v0` for `gymnasium.make` and
`gymnasium.make_vec`.

Install the `gym` extra (`pip install 'anl-ti[gym]'`). Importing this module
registers the environments; each is built from an environment spec
(`anl_ti.envs.registry`, docs/architecture.md "Environment specs"): its
environment, its belief updater (perception + filter) and its metrics, so the
adapter knows nothing of one kind's internals.

    import gymnasium, anl_ti.gym
    env = gymnasium.make("anl/Maze2D-v0", size=7, episode_length=15)
    envs = gymnasium.make_vec("anl/Maze2D-v0", num_envs=256)  # AnlVectorEnv: one batched env
    office = gymnasium.make("anl/Office-v0", lights="off")  # the office, test frames without lights
    same = anl_ti.gym.make("maze2d", size=7)  # by the kind's name; make_vector("maze2d", 256) the batched one

Each kind's id, factory options (with their defaults), observation bounds and worlds type are its
spec's `gym` (`anl_ti.envs.specs.GymKind`); `ENV_IDS` maps each kind's name to its id. Maze3D and the
office see through `scan` unless `perception=` says otherwise, as the CLI does: the paper's setting
(the map design, the memory images and the frames; the office through its own shipped network).

Observation (a Dict, for an H x W grid and episodes of L actions):
  belief       Box(0, 1 + 1e-6, (4, H, W), float32)  the Bayes filter's belief after the last observation,
               orientation 0 east, 1 north, 2 west, 3 south (anl_ti.conventions)
  map          Box(0, 1, (H, W), uint8)  the map design, 1 = wall
  observation  Maze2D: Box(0, H, (), int32) the depth ahead; Maze3D and the office: Box(0, 255,
               (60, 108, 3), uint8) the first-person frame (RGB)
  step         Discrete(L + 1)  actions taken so far
Actions: Discrete(3), TURN_LEFT = 0, TURN_RIGHT = 1, FORWARD = 2.
Reward (the paper's, as `anl_ti.metrics.step_reward` gives it to A3C):
  after every action the belief's largest mass, plus 1 after the last action if the
  episode is accurate by the kind's "acc" metric (anl_ti.metrics).
An episode terminates after L actions (the step is part of the observation, so this
is the task's end, not a truncation). `info` holds the true belief cell
("true_state": row, col, orientation), hidden from the observation, and at the end the
metrics' flags by name.

Seeds: `reset(seed=s)` plays episode 0 of the seed s; `reset(seed=s, options={"episode_id": k})`
episode k. The vector env's sub-environment b plays episode b of its seed, so it
agrees with a single env reset with {"episode_id": b}. `options={"worlds": W}`
runs on fixed worlds (e.g. a slice of the spec's test worlds, one per environment).
The vector env autoresets in the next step (Gymnasium's NEXT_STEP mode): every
episode of a batch has the same length, so all end, and restart, together.

Bad input (a size, an episode length, num_envs past the memory, a seed or an episode id out of the
CLI's ranges, options of the wrong type or key) raises `GymInputError`, before anything is allocated.
"""
import functools
import reprlib
from collections.abc import Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from anl_ti import limits
from anl_ti.errors import AnlError

try:
    import gymnasium
    from gymnasium import spaces
    from gymnasium.vector import AutoresetMode, VectorEnv
    from gymnasium.vector.utils import batch_space
except ImportError as exc:  # the optional extra
    raise AnlError("the Gymnasium adapter needs gymnasium: pip install 'anl-ti[gym]'") from exc

from anl_ti.conventions import NUM_ACTIONS, NUM_ORIENTATIONS
from anl_ti.envs.registry import ENV_NAMES, env_spec
from anl_ti.envs.specs import EnvSpec, GymKind
from anl_ti.metrics import step_reward
from anl_ti.runtime import init_taichi


class GymInputError(AnlError, gymnasium.error.Error, ValueError):
    """Bad input to the adapter: a Gymnasium error and a ValueError, as the project's AnlError."""


@contextmanager
def _as_input_error():
    """Re-raise the project's AnlError (a spec's options, a memory estimate, a reset's worlds) as GymInputError."""
    try:
        yield
    except GymInputError:
        raise
    except AnlError as exc:
        raise GymInputError(str(exc)) from None


def _checked_integer(name: str, value, low: int, high: int | None = None) -> int:
    """`value` as an int in low..high (an int or NumPy integer, not a bool), else a GymInputError naming it."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < low or (
            high is not None and value > high):
        bounds = f"in {low}..{high}" if high is not None else f"of at least {low}"
        raise GymInputError(f"{name} must be an integer {bounds}, got {value!r}")
    return int(value)


def _checked_seed(seed) -> int | None:
    return None if seed is None else _checked_integer("seed", seed, 0, limits.SEED_MAX)


def _checked_episode_length(episode_length) -> int:
    return _checked_integer("episode_length", episode_length, 1, limits.EPISODE_LENGTH_MAX)


BELIEF_MAX = 1.0 + 1e-6  # a probability, up to the rounding of the filter's normalisation (a few ulp)
RENDER_MODES = ("rgb_array",)
RENDER_FPS = 4


def observation_space(spec: EnvSpec, size: int, episode_length: int) -> spaces.Dict:
    """The Dict space of one environment's observation (see the module docstring)."""
    if spec.gym is None:
        raise AnlError(f"no Gymnasium adapter for environment '{spec.name}' (its spec has no `gym`)")
    low, high, shape, dtype = spec.gym.observation(size)
    return spaces.Dict({
        "belief": spaces.Box(0.0, BELIEF_MAX, shape=(NUM_ORIENTATIONS, size, size), dtype=np.float32),
        "map": spaces.Box(0, 1, shape=(size, size), dtype=np.uint8),
        "observation": spaces.Box(low, high, shape=shape, dtype=dtype),
        "step": spaces.Discrete(episode_length + 1),
    })


@dataclass(frozen=True)
class StepOutcome:
    """What one batched step brings, as NumPy arrays."""

    rewards: np.ndarray  # (B,) float64
    terminated: np.ndarray  # (B,) bool
    info: dict[str, np.ndarray]


class BatchedEpisodes:
    """B episodes of one spec stepped together: the environment, then the belief updater; NumPy in and out.

    Both Gymnasium forms drive this, the single env with B = 1.
    """

    def __init__(self, spec: EnvSpec, size: int, episode_length: int, batch_size: int, copy: bool = True):
        episode_length = _checked_episode_length(episode_length)
        batch_size = _checked_integer("num_envs", batch_size, 1)  # its upper bound is the memory estimate
        with _as_input_error():
            limits.check_memory(limits.gym_batch_bytes(size, batch_size, spec.first_person),
                                f"a batch of {batch_size} {spec.name} environments")
        init_taichi()
        self.copy = copy
        self.spec = spec
        self.size = size
        self.episode_length = episode_length
        self.env = spec.make_env(size, episode_length, batch_size)
        self.updater = spec.updater()
        self.belief = None  # (B, 4, H, W) the updater's latest
        self.observation = None  # the environment's latest
        self.previous_belief = None  # (B, 4, H, W) a copy of the belief before the last step, when kept
        self.last_actions = None  # (B,) int32 the last step's actions
        self._map = None  # (B, H, W) uint8, the episode's maps
        self.keep_previous = False  # set by a renderer, which draws the step from the belief before it

    @property
    def batch_size(self) -> int:
        return self.env.batch_size

    @property
    def finished(self) -> bool:
        """Every episode has taken its last action (all have the same length)."""
        return self.env.step_count == self.episode_length

    def reset(self, seed: int | None, episode_ids: np.ndarray | None, worlds: Any = None) -> None:
        if worlds is not None:
            self.observation = self.env.reset(worlds=worlds)
        elif seed is not None:
            self.observation = self.env.reset(seed=seed, episode_ids=episode_ids)
        else:
            self.observation = self.env.reset()
        self.belief = self.updater.reset(self.env, self.observation)
        self._map = self.env.maps.numpy().copy()  # fixed for the episode
        self.previous_belief = None
        self.last_actions = None

    def step(self, actions: torch.Tensor) -> StepOutcome:
        """One step of every episode by (B,) int32 `actions` (checked by the caller: `checked_actions`)."""
        if self.keep_previous:
            self.previous_belief = self.belief.clone()
        self.observation, done, _ = self.env.step(actions)
        self.belief = self.updater.step(self.belief, actions, self.observation, self.env)
        self.last_actions = actions
        info = {"true_state": self.env.true_states().numpy()}
        accurate = None
        if self.finished:
            metrics = self.spec.measure(self.env, self.updater, self.belief)
            info.update({name: flags.numpy() for name, flags in metrics.items()})
            accurate = metrics["acc"]
        rewards = step_reward(self.updater.peaks(self.belief).value, accurate)  # (B,)
        return StepOutcome(rewards.numpy().astype(np.float64), done.numpy(), info)

    def observations(self) -> dict[str, np.ndarray]:
        """The batched observation dict: fresh arrays, or with `copy` off views of the environment's and the
        updater's buffers (valid until the next step; Maze2D's belief until the step after)."""
        arrays = {
            "belief": self.belief.numpy(),  # (B, 4, H, W)
            "map": self._map,  # (B, H, W)
            "observation": np.asarray(self.observation),  # (B,) depth or (B, 60, 108, 3) frames
        }
        if self.copy:
            arrays = {key: value.copy() for key, value in arrays.items()}
        arrays["step"] = np.full(self.batch_size, self.env.step_count, dtype=np.int64)
        return arrays

    def start_info(self) -> dict[str, np.ndarray]:
        return {"true_state": self.env.true_states().numpy()}


def checked_actions(actions, batch_size: int) -> torch.Tensor:
    """(B,) int32 tensor of a step's actions, or a GymInputError naming what is wrong."""
    actions = np.asarray(actions)
    if actions.shape != (batch_size,) or actions.dtype.kind not in "iu" or not (
            0 <= actions.min() and actions.max() < NUM_ACTIONS):
        raise GymInputError(f"expected {batch_size} integer actions in 0..{NUM_ACTIONS - 1}")
    return torch.from_numpy(actions.astype(np.int32, copy=False))


def _reset_options(options, allowed: tuple[str, ...]) -> dict:
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise GymInputError(f"options must be a dict with keys among {', '.join(allowed)}, "
                            f"got {type(options).__name__}")
    unknown = set(options) - set(allowed)
    if unknown:
        raise GymInputError(f"unknown reset options {sorted(map(str, unknown))} (known: {', '.join(allowed)})")
    return dict(options)


def _checked_worlds(spec: EnvSpec, worlds, batch_size: int):
    """options["worlds"] of the kind's type, one per environment (None: the kind's random worlds)."""
    if worlds is None:
        return None
    if not spec.gym.is_worlds(worlds):
        raise GymInputError(f"options['worlds'] must be {spec.gym.worlds_description}, got {type(worlds).__name__}")
    if len(worlds) != batch_size:
        raise GymInputError(f"options['worlds'] must hold {batch_size} episodes, one per environment, got {len(worlds)}")
    return worlds


def _checked_episode_ids(name: str, ids, seed: int | None, worlds, count: int) -> np.ndarray:
    """(count,) int64 episode ids of the seed, each in 0..EPISODE_ID_MAX; refused without a seed or beside worlds."""
    ids = np.asarray(ids)
    if ids.shape != (count,) or ids.dtype.kind not in "iu" or not (
            0 <= ids.min() and ids.max() <= limits.EPISODE_ID_MAX):
        raise GymInputError(f"{name} must be {count} integer(s) in 0..{limits.EPISODE_ID_MAX}, "
                            f"got {reprlib.repr(ids.tolist())}")  # a long list abridged: one line
    if seed is None:
        raise GymInputError(f"{name} numbers episodes of a seed: pass seed= too")
    if worlds is not None:
        raise GymInputError(f"{name} numbers episodes of a seed's random worlds; options['worlds'] brings its own")
    return ids.astype(np.int64)


class AnlEnv(gymnasium.Env):
    """One environment of a spec as a `gymnasium.Env` (see the module docstring)."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": RENDER_FPS}

    def __init__(self, spec: EnvSpec, size: int, episode_length: int, render_mode: str | None = None):
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise GymInputError(f"unknown render mode '{render_mode}' (choose from {', '.join(RENDER_MODES)})")
        self.render_mode = render_mode
        self.episodes = BatchedEpisodes(spec, size, episode_length, 1)
        self.episodes.keep_previous = render_mode is not None
        self.observation_space = observation_space(spec, size, episode_length)
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self._renderer = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        seed = _checked_seed(seed)
        options = _reset_options(options, ("episode_id", "worlds"))
        worlds = _checked_worlds(self.episodes.spec, options.get("worlds"), 1)
        episode_ids = None
        if "episode_id" in options:
            episode_id = _checked_integer("options['episode_id']", options["episode_id"], 0, limits.EPISODE_ID_MAX)
            episode_ids = _checked_episode_ids("options['episode_id']", [episode_id], seed, worlds, 1)
        elif seed is not None:
            episode_ids = np.zeros(1, dtype=np.int64)
        super().reset(seed=seed)
        with _as_input_error():
            self.episodes.reset(seed, episode_ids, worlds)
        if self._renderer is not None:
            self._renderer.restart()
        return self._observation(), _single(self.episodes.start_info())

    def step(self, action):
        if not self.action_space.contains(action):
            raise GymInputError(f"action must be one of 0..{NUM_ACTIONS - 1}, got {action!r}")
        outcome = self.episodes.step(checked_actions([action], 1))
        return self._observation(), float(outcome.rewards[0]), bool(outcome.terminated[0]), False, _single(outcome.info)

    def render(self):
        if self.render_mode is None:
            return None
        if self._renderer is None:
            from anl_ti.render.episode import LiveRenderer

            self._renderer = LiveRenderer(self.episodes)
        return self._renderer.frame()

    def _observation(self) -> dict:
        batched = self.episodes.observations()
        single = {key: np.asarray(value[0]) for key, value in batched.items()}
        single["step"] = int(single["step"])
        return single


def _single(info: dict[str, np.ndarray]) -> dict:
    return {key: value[0] for key, value in info.items()}


class AnlVectorEnv(VectorEnv):
    """B environments of a spec as one `gymnasium.vector.VectorEnv`: each step is one step of the batched
    environment and one of the batched belief updater, with no loop over the environments. With
    `copy=False` the observations are views of the batched buffers (as Gymnasium's `copy` option)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, spec: EnvSpec, size: int, episode_length: int, num_envs: int, copy: bool = True):
        self.episodes = BatchedEpisodes(spec, size, episode_length, num_envs, copy)
        self.num_envs = num_envs
        self.single_observation_space = observation_space(spec, size, episode_length)
        self.single_action_space = spaces.Discrete(NUM_ACTIONS)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._needs_reset = False

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None and not isinstance(seed, (int, np.integer)):
            raise GymInputError("the vector env takes one seed: sub-environment b plays episode b of it")
        seed = _checked_seed(seed)
        options = _reset_options(options, ("episode_ids", "worlds"))
        worlds = _checked_worlds(self.episodes.spec, options.get("worlds"), self.num_envs)
        episode_ids = None
        if "episode_ids" in options:
            episode_ids = _checked_episode_ids("options['episode_ids']", options["episode_ids"], seed, worlds,
                                               self.num_envs)
        super().reset(seed=seed)
        with _as_input_error():
            self.episodes.reset(seed, episode_ids, worlds)
        self._needs_reset = False
        return self.episodes.observations(), self.episodes.start_info()

    def step(self, actions):
        if self._needs_reset:  # NEXT_STEP autoreset: this step starts the next episodes and ignores the actions
            observations, info = self.reset()
            nothing = np.zeros(self.num_envs, dtype=bool)
            return observations, np.zeros(self.num_envs), nothing, nothing.copy(), info
        outcome = self.episodes.step(checked_actions(actions, self.num_envs))
        self._needs_reset = self.episodes.finished
        truncated = np.zeros(self.num_envs, dtype=bool)
        return self.episodes.observations(), outcome.rewards, outcome.terminated, truncated, outcome.info


def _kind(name: str) -> GymKind:
    gym = env_spec(name).gym
    if gym is None:
        raise AnlError(f"no Gymnasium adapter for environment '{name}' (its spec has no `gym`)")
    return gym


def _resolved(name: str, options: dict) -> tuple[EnvSpec, int, int]:
    """The spec, map side and episode length of kind `name` for the factory's keyword options."""
    episode_length = options.pop("episode_length", None)
    with _as_input_error():
        spec, size = _kind(name).make(**options)
    return spec, size, spec.default_episode_length if episode_length is None else episode_length


def make(name: str, render_mode: str | None = None, **options) -> AnlEnv:
    """One environment of kind `name`: its spec's Gymnasium options (e.g. Maze2D: size; Maze3D: landmarks,
    textures, perception, perception_checkpoint; the office: lights, ...) and episode_length."""
    spec, size, episode_length = _resolved(name, options)
    return AnlEnv(spec, size, episode_length, render_mode)


def make_vector(name: str, num_envs: int = 1, copy: bool = True, **options) -> AnlVectorEnv:
    """`num_envs` environments of kind `name` as one batched vector env (options as `make`'s)."""
    spec, size, episode_length = _resolved(name, options)
    return AnlVectorEnv(spec, size, episode_length, num_envs, copy)


def _register(name: str) -> None:
    env_id = _kind(name).env_id
    if env_id not in gymnasium.registry:
        gymnasium.register(id=env_id, entry_point=functools.partial(make, name),
                           vector_entry_point=functools.partial(make_vector, name))


ENV_IDS = {name: _kind(name).env_id for name in ENV_NAMES if env_spec(name).gym is not None}
for _name in ENV_IDS:
    _register(_name)
