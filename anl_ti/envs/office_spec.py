"""The office spec: the shipped office plan (anl_ti/world/office.py) in the Maze3D environment.

The environment is Maze3D's (the same motion model, camera and 70 x 70 grid) on the one
office world; `OfficeOptions.lights` says whether the observations are rendered with the
lights on or off, while the perception's memory images and rendered views always see the
office lit (as in the paper: the map is known with the lights on). The policy, the
perceptual models and the filter are Maze3D's, so a Maze3D ANL checkpoint runs here unchanged
(`policy_envs`): `anl transfer maze3d-to-office`. The `scan` perception sees through the office's
own depth network (SCAN_NETWORK, trained on the office plan lit at random: `anl train-perception
office`; the paper trains its office model on the office, lights on), except where a policy
file brings its own (a transferred Maze3D policy sees through the Maze3D network it holds).

Test episodes: 1000 seeded starts on the office (uniform where the agent's disc fits,
orientation uniform; anl_ti/world/test_worlds.py `test_episodes`), the same for both lights.
Training draws random starts on the office, lights on; validation has starts of its own seed.
"""
import functools
from dataclasses import dataclass

import numpy as np

from anl_ti.envs import maze3d_spec
from anl_ti.envs.maze3d import RANDOM_LIGHTS, EpisodeSet, Maze3D, Maze3DConfig, random_start
from anl_ti.envs.scan_worlds import PlanWorlds
from anl_ti.envs.specs import EnvSpec, GymKind
from anl_ti.errors import AnlError
from anl_ti.filters.filter3d import Filter3D
from anl_ti.metrics import belief_entropy, maze3d_metrics
from anl_ti.models.anl3d import ANL3D, architecture_for
from anl_ti.perception.adaptation import AdaptationConfig
from anl_ti.perception.registry import PERCEPTIONS
from anl_ti.conventions import LIGHTS
from anl_ti.world.office import GRID_SIZE, office_world
from anl_ti.world.test_worlds import TEST_EPISODES, test_episodes

NAME = "office"
VALIDATION_START_SEED = 1  # validation starts differ from the test starts (seed 0)
# The flags of `anl eval` and `anl train` the office takes beyond the common ones (it trains lit).
EVAL_FLAGS = ("lights", "perception")
TRAIN_FLAGS = ("perception", "init_perception", "warmup_minutes")
# The depth-scan network the office's `scan` sees through: trained on the office plan, lit at random
# (`anl train-perception office`; the paper trains its office model on the office, lights on).
SCAN_NETWORK = "office-depth-scan.pt"
# The office is one world, adapted to once for all its episodes, and its rooms and furniture need more of
# its memory images than a maze's corridors: with 64, ANL fell from 0.749 to 0.723 (docs/paper-setting.md).
SCAN_ADAPTATION = AdaptationConfig(images=256)


@dataclass(frozen=True)
class OfficeOptions:
    lights: str = "on"  # the observations' lighting (the map is always known lit)
    perception: str = "hog"  # a name of anl_ti.perception.registry
    perception_checkpoint: str | None = None  # where a `learned` perception's weights come from

    def __post_init__(self):
        if self.lights not in LIGHTS:
            raise AnlError(f"unknown lights '{self.lights}' (choose from {', '.join(LIGHTS)})")
        if self.perception not in PERCEPTIONS:
            raise AnlError(f"unknown perception '{self.perception}' (choose from {', '.join(sorted(PERCEPTIONS))})")


def _check_size(size: int) -> None:
    if size != GRID_SIZE:
        raise AnlError(f"the office is on a {GRID_SIZE}x{GRID_SIZE} grid, not {size}x{size}")


def office_episodes(count: int = TEST_EPISODES, seed: int = 0, start_seed: int = 0) -> EpisodeSet:
    """`count` episodes on the office from seeded starts (`start_seed`), motion noise from `seed`."""
    world = office_world()
    starts = test_episodes([world], count, seed=start_seed, agent_radius=Maze3DConfig.agent_radius)
    return EpisodeSet((world,), starts.episode_ids, starts.world_index, starts.starts, seed)


class OfficeEnv(Maze3D):
    """Maze3D in the office: a reset without worlds (as Gymnasium's) puts every environment in the
    office, from random starts; with worlds (the evaluator's episode sets) it is Maze3D's."""

    def _training_worlds(self, designs) -> list:
        if designs is not None:
            raise AnlError("the office is one floor plan: reset takes no designs")
        return [office_world()] * self.batch_size


def make_office(options: OfficeOptions, size: int, episode_length: int, batch_size: int) -> OfficeEnv:
    _check_size(size)
    return OfficeEnv(Maze3DConfig(lights=options.lights, episode_length=episode_length), batch_size)


def test_worlds(options: OfficeOptions, size: int) -> EpisodeSet:
    _check_size(size)
    return office_episodes()


def load_worlds(options: OfficeOptions, path: str, size: int) -> EpisodeSet:
    raise AnlError("the office is one shipped floor plan; --mazes is for maze2d and maze3d")


class OfficeTrainingEpisodes:
    """Training draws: `count` episodes in the office from random starts, the noise seed drawn too."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.world = office_world()

    def draw(self, count: int) -> EpisodeSet:
        radius = Maze3DConfig.agent_radius
        starts = np.array([[*position, orientation] for position, orientation in
                           (random_start(self.world, radius, self.rng) for _ in range(count))])
        seed = int(self.rng.integers(np.iinfo(np.int64).max))
        return EpisodeSet((self.world,), np.arange(count, dtype=np.int64), np.zeros(count, dtype=np.int64), starts, seed)


def training_episodes(options: OfficeOptions, size: int, pool_size: int, validation_count: int,
                      rng) -> OfficeTrainingEpisodes:
    _check_size(size)
    return OfficeTrainingEpisodes(rng)


def validation_episodes(options: OfficeOptions, size: int, count: int) -> EpisodeSet:
    _check_size(size)
    return office_episodes(count, start_seed=VALIDATION_START_SEED)


# The lighting of each split of the depth-scan network's office frames (anl_ti/envs/scan_worlds.py): it learns
# lit at random, is chosen lit as the map is known, and is reported with the lights off (never chosen by).
SCAN_LIGHTS = {"train": RANDOM_LIGHTS, "validation": "on", "held-out": "off"}


def scan_worlds(split: str, count: int, furnished: float = 0.0) -> PlanWorlds:
    """The office's frames for the depth-scan network: the one plan, lit as the split says (SCAN_LIGHTS); it has
    its own furniture, so no random furniture goes in."""
    if furnished > 0:
        raise AnlError("the office has its own furniture: --furnished is for maze3d")
    return PlanWorlds(OfficeEnv(Maze3DConfig(lights=SCAN_LIGHTS[split]), count))


def eval_options(given: dict) -> tuple:
    """What `anl eval office [--lights on|off]` means: the test frames' lighting (the map is known lit)."""
    return (("lights", given.get("lights") or OfficeOptions.lights),)


def train_options(given: dict) -> tuple:
    """`anl train office --perception P`: on the office plan, lights on, through P."""
    return (("lights", "on"), ("perception", given["perception"]))


def policy_file(options: OfficeOptions, size: int, episode_length: int) -> str:
    """The file an office policy through a perception is saved as, and shipped under (checkpoints/)."""
    return f"{NAME}-{options.perception}.pt"


def shipped_policy(options: OfficeOptions, size: int, episode_length: int):
    """What `anl eval office --perception P` runs by default: the office's policy through P where one is shipped
    (render-lcn: office-render-lcn.pt, the known world's; scan: office-scan.pt, the paper's setting, seeing
    through the office's depth network SCAN_NETWORK; both trained on the office), else the Maze3D one through P,
    transferred without fine-tuning."""
    from anl_ti.models.checkpoint import shipped_path

    own = shipped_path(policy_file(options, size, episode_length))
    if own.is_file():
        return own
    return maze3d_spec.shipped_policy(maze3d_spec.Maze3DOptions(perception=options.perception), size, episode_length)


def missing_policy(options: OfficeOptions, size: int, episode_length: int) -> str:
    return (f"no shipped office or Maze3D policy sees through --perception {options.perception} "
            f"({policy_file(options, size, episode_length)} and {shipped_policy(options, size, episode_length).name} "
            "are not there; a Maze3D one transfers: anl transfer maze3d-to-office --checkpoint FILE)")


def gym_spec(lights: str = OfficeOptions.lights, perception: str = maze3d_spec.DEFAULT_PERCEPTION,
             perception_checkpoint: str | None = OfficeOptions.perception_checkpoint) -> tuple[EnvSpec, int]:
    """anl/Office-v0's options (OfficeOptions'); the grid is the office's."""
    return spec(OfficeOptions(lights=lights, perception=perception, perception_checkpoint=perception_checkpoint)), GRID_SIZE


Options = OfficeOptions  # the registry's name for a kind's options


def spec(options: OfficeOptions) -> EnvSpec:
    return EnvSpec(
        name=NAME,
        make_env=functools.partial(make_office, options),
        test_worlds=functools.partial(test_worlds, options),
        load_worlds=functools.partial(load_worlds, options),
        make_perception=functools.partial(maze3d_spec.make_perception, options, SCAN_NETWORK, SCAN_ADAPTATION),
        make_filter=Filter3D,
        architecture=architecture_for(options.perception),
        build_policy=functools.partial(ANL3D, perception=options.perception),
        make_trained_updater=functools.partial(maze3d_spec.trained_updater, options, adaptation=SCAN_ADAPTATION),
        metrics=maze3d_metrics,
        reported_metrics=("acc", "acc_within1"),
        training_worlds=functools.partial(training_episodes, options),
        validation_worlds=functools.partial(validation_episodes, options),
        make_state_features=functools.partial(maze3d_spec.make_state_features, options, SCAN_NETWORK),
        figures=(("mean_entropy_final", belief_entropy),),
        policy_envs=("maze3d",),
        teachers=("explore", "aml-slow"),
        policy_reads_observation=False,
        first_person=True,
        line_fields=("lights",),
        default_size=GRID_SIZE,
        fixed_size=True,
        default_episode_length=maze3d_spec.EPISODE_LENGTH,
        eval_flags=EVAL_FLAGS,
        eval_options=eval_options,
        train_flags=TRAIN_FLAGS,
        train_options=train_options,
        train_defaults=maze3d_spec.TRAIN_DEFAULTS,
        default_perception=maze3d_spec.DEFAULT_PERCEPTION,
        policy_file=functools.partial(policy_file, options),
        shipped_policy=functools.partial(shipped_policy, options),
        missing_policy=functools.partial(missing_policy, options),
        table="anl_ti.table_office",
        gym=GymKind("anl/Office-v0", gym_spec, maze3d_spec.frame_bounds, maze3d_spec.is_world_list,
                    maze3d_spec.WORLDS_DESCRIPTION),
        scan_worlds=scan_worlds,
        scan_network=SCAN_NETWORK,
    )
