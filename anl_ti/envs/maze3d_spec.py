"""The Maze3D spec: textured mazes in first person, a perceptual model by name, the 3D Bayes filter.

What differs from Maze2D is chosen by `Maze3DOptions` (landmarks K, texture split,
perceptual model, the checkpoint a learned perception comes from); `spec(options)`
builds the `EnvSpec`. Worlds are `EpisodeSet`s: the test set is the 20 fixed test
worlds of (split, K) with 50 seeded starts each (anl_ti/world/test_worlds.py); a
maze file of 19 x 19 designs gives test worlds on its designs, textured and
landmarked as the shipped ones. The belief grid is the world grid (70 x 70), so
`size` is the grid side.
"""
import dataclasses
import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from anl_ti.datasets import load_maze3d_designs
from anl_ti.envs.maze3d import OBSERVATION_LIGHTS, RANDOM_LIGHTS, EpisodeSet, Maze3D, Maze3DConfig, random_start
from anl_ti.envs.scan_worlds import DesignWorlds
from anl_ti.envs.specs import EnvSpec, GymKind
from anl_ti.errors import AnlError
from anl_ti.filters.filter3d import Filter3D
from anl_ti.maze import load_maze_set
from anl_ti.metrics import belief_entropy, maze3d_metrics
from anl_ti.models.anl3d import ANL3D, LEARNED, PERCEPTION_MODULES, SCAN, architecture_for
from anl_ti.perception.adaptation import AdaptationConfig
from anl_ti.perception.registry import PERCEPTIONS, build_perception
from anl_ti.pipeline import PerceptionFilter, TrainedPerceptionFilter
from anl_ti.perception.state_features import state_feature_source
from anl_ti.world.maze_world import LANDMARK_COUNTS, World, build_world
from anl_ti.world.test_worlds import test_episode_set
from anl_ti.world.textures import SPLITS, make_texture_bank

NAME = "maze3d"
GRID_SIZE = Maze3DConfig().world.grid_size
EPISODE_LENGTH = Maze3DConfig.episode_length  # actions per episode (the paper's 30), the office's too
DEFAULT_LANDMARKS = 5  # the landmark count a command takes when none is given
TRAINING_SPLIT = "seen"  # every training world is textured from the seen split
SCAN_NETWORK = "maze3d-depth-scan.pt"  # the shipped depth-scan network (anl train-perception maze3d)
# How `scan` adapts to each world: the defaults (64 memory images a world; a test column has 20 worlds).
SCAN_ADAPTATION = AdaptationConfig()
# --lighting: the observations' lighting in training (the map is always known lit); random draws it per
# episode (anl_ti/world/maze_world.py `random_lighting`).
TRAIN_LIGHTINGS = ("on", "random")
# What `anl train` takes for Maze3D (and the office) where it is not given: 4 episodes per world (its views
# are the expensive part), validations of 100 episodes every 10 minutes, 3 hours unless told otherwise; a
# smaller step and a larger entropy bonus, because at the paper's 0.001 and 0.01 the untrained critic's
# large advantages saturate the policy within minutes on turning in place (it sees four views of one cell:
# a sharp belief soon, and a local optimum).
TRAIN_DEFAULTS = (("envs_per_worker", 32), ("eval_every_seconds", 600.0), ("validation_episodes", 100),
                  ("minutes", 180.0), ("learning_rate", 3e-4), ("entropy_weight", 0.1), ("teacher_envs", 32))
# The perception every command takes where --perception is not given, the paper's setting: a depth scan read
# from the frame and matched against the map design, adapted and calibrated on the memory images
# (docs/paper-setting.md).
DEFAULT_PERCEPTION = "scan"
# The shipped policies are named by K and perception, maze3d-kK-PERCEPTION.pt (render-lcn: one per K, the
# known-world reference); a perception named here has one policy, trained at that K, that every K runs.
SHIPPED_AT_LANDMARKS = {"scan": 10}
# The flags of `anl eval` and `anl train` Maze3D takes beyond the common ones.
EVAL_FLAGS = ("landmarks", "unseen_textures", "perception")
TRAIN_FLAGS = ("landmarks", "perception", "lighting", "init_perception", "warmup_minutes")


@dataclass(frozen=True)
class Maze3DOptions:
    landmarks: int = DEFAULT_LANDMARKS
    textures: str = "seen"  # the split the test worlds are textured from
    perception: str = "hog"  # a name of anl_ti.perception.registry
    perception_checkpoint: str | None = None  # where a `learned` perception's weights come from
    lights: str = "on"  # the observations' lighting (OBSERVATION_LIGHTS; random: `anl train --lighting random`)

    def __post_init__(self):
        if self.lights not in OBSERVATION_LIGHTS:
            raise AnlError(f"unknown lights '{self.lights}' (choose from {', '.join(OBSERVATION_LIGHTS)})")
        if self.landmarks not in LANDMARK_COUNTS:
            raise AnlError(f"landmarks must be one of {', '.join(map(str, LANDMARK_COUNTS))}, got {self.landmarks}")
        if self.textures not in SPLITS:
            raise AnlError(f"unknown texture split '{self.textures}' (choose from {', '.join(SPLITS)})")
        if self.perception not in PERCEPTIONS:
            raise AnlError(f"unknown perception '{self.perception}' (choose from {', '.join(sorted(PERCEPTIONS))})")


def _check_size(size: int) -> None:
    if size != GRID_SIZE:
        raise AnlError(f"Maze3D worlds are {GRID_SIZE}x{GRID_SIZE} grids, not {size}x{size}")


def make_maze3d(options: Maze3DOptions, size: int, episode_length: int, batch_size: int) -> Maze3D:
    _check_size(size)
    config = Maze3DConfig(landmarks=options.landmarks, textures=options.textures, episode_length=episode_length,
                          lights=options.lights)
    return Maze3D(config, batch_size)


def test_episodes(options: Maze3DOptions, size: int) -> EpisodeSet:
    _check_size(size)
    return test_episode_set(options.textures, options.landmarks)


def file_episodes(options: Maze3DOptions, path: str, size: int) -> EpisodeSet:
    """Test worlds on the designs of a maze file (any generator), textured and landmarked as the shipped ones."""
    _check_size(size)
    design_size = Maze3DConfig().world.design_size
    return test_episode_set(options.textures, options.landmarks, load_maze_set(path, expected_size=design_size).designs)


def make_perception(options: Maze3DOptions, scan_network: str = SCAN_NETWORK,
                    adaptation: AdaptationConfig = SCAN_ADAPTATION):
    """The options' perception; one with weights (`scan`, `learned`) reads them from the options' file, else
    the shipped one of its kind (`scan`: checkpoints/`scan_network`, adapted to each world as `adaptation` says)."""
    if options.perception in PERCEPTION_MODULES:
        from anl_ti.models.checkpoint import load_perception_model, shipped_perception_path

        checkpoint = options.perception_checkpoint or shipped_perception_path(options.perception, scan_network)
        if checkpoint is None:
            raise AnlError(f"the {options.perception} perception needs a checkpoint: pass --checkpoint FILE "
                           "(or --perception scan|hog|render)")
        model = load_perception_model(checkpoint, options.perception)
        if options.perception == SCAN:
            return build_perception(SCAN, model=model, adaptation=adaptation)
        return build_perception(options.perception, model=model)
    return build_perception(options.perception)


# Training draws in one world before the next is built: a fixed perception (`render`) renders
# its views of a world once, which costs about as much as one episode of 32 environments.
EPISODES_PER_WORLD = 4


class TrainingEpisodes:
    """Training draws: each draw is `count` episodes in ONE world (a training design, textures
    and landmarks re-drawn from the seen split), so that the memory images and their features
    are computed once per draw; a world serves EPISODES_PER_WORLD draws; random starts; the
    noise seed drawn too."""

    def __init__(self, options: Maze3DOptions, rng: np.random.Generator):
        self.options = options
        self.rng = rng
        self.designs = load_maze3d_designs("train").designs
        self.config = Maze3DConfig(landmarks=options.landmarks, textures=TRAINING_SPLIT)
        self.bank = make_texture_bank(self.config.texture_seed)
        self.world = None
        self.draws_in_world = 0

    def draw(self, count: int) -> EpisodeSet:
        if self.world is None or self.draws_in_world == EPISODES_PER_WORLD:
            design = self.designs[self.rng.integers(len(self.designs))]
            self.world = build_world(design, self.config.world, self.bank, self.options.landmarks, TRAINING_SPLIT,
                                     self.rng)
            self.draws_in_world = 0
        self.draws_in_world += 1
        world = self.world
        starts = np.array([[*position, orientation] for position, orientation in
                           (random_start(world, self.config.agent_radius, self.rng) for _ in range(count))])
        seed = int(self.rng.integers(np.iinfo(np.int64).max))
        return EpisodeSet((world,), np.arange(count, dtype=np.int64), np.zeros(count, dtype=np.int64), starts, seed)


def training_episodes(options: Maze3DOptions, size: int, pool_size: int, validation_count: int, rng) -> TrainingEpisodes:
    _check_size(size)
    return TrainingEpisodes(options, rng)


def validation_episodes(options: Maze3DOptions, size: int, count: int) -> EpisodeSet:
    """`count` episodes on the held-out validation designs, seen textures (model selection)."""
    _check_size(size)
    return test_episode_set(TRAINING_SPLIT, options.landmarks, load_maze3d_designs("validation").designs, count)


def trained_updater(options: Maze3DOptions, model: ANL3D, adaptation: AdaptationConfig = SCAN_ADAPTATION) -> PerceptionFilter:
    """The model's own perceptual CNN against the memory images, then the 3D filter; a model
    without a CNN sees through the options' fixed perception."""
    if model.perception is None:
        return PerceptionFilter(make_perception(options), Filter3D())
    if isinstance(model.perception, PERCEPTION_MODULES[SCAN]):  # supervised before, not trained through
        return PerceptionFilter(build_perception(SCAN, model=model.perception, adaptation=adaptation), Filter3D())
    return TrainedPerceptionFilter(build_perception(LEARNED, model=model.perception), Filter3D())


def scan_worlds(split: str, count: int, furnished: float = 0.0) -> DesignWorlds:
    """The depth-scan network's frames (anl_ti/envs/scan_worlds.py): training designs, seen textures, a share
    `furnished` of them with random furniture; validation designs, seen textures (choosing); validation designs,
    unseen textures (held out); lit at random. Validation is of the mazes as they are."""
    designs, textures = {"train": ("train", TRAINING_SPLIT), "validation": ("validation", TRAINING_SPLIT),
                         "held-out": ("validation", "unseen")}[split]
    return DesignWorlds(designs, textures, RANDOM_LIGHTS, count, furnished if split == "train" else 0.0)


def make_state_features(options: Maze3DOptions, scan_network: str = SCAN_NETWORK):
    """AML's world model: what the options' perception (`scan`: through checkpoints/`scan_network`, the env
    kind's own) predicts every state looks like (StateFeatureSource)."""
    return state_feature_source(make_perception(options, scan_network))


def eval_options(given: dict) -> tuple:
    """What `anl eval maze3d [--landmarks K] [--unseen-textures]` means: the test worlds' K and texture split."""
    landmarks = DEFAULT_LANDMARKS if given.get("landmarks") is None else given["landmarks"]
    return (("landmarks", landmarks), ("textures", "unseen" if given.get("unseen_textures") else "seen"))


def train_options(given: dict) -> tuple:
    """What `anl train maze3d [--landmarks K] --perception P [--lighting L]` trains on and through."""
    lighting = given.get("lighting")
    if lighting not in (None, *TRAIN_LIGHTINGS):
        raise AnlError(f"unknown lighting '{lighting}' (choose from {', '.join(TRAIN_LIGHTINGS)})")
    landmarks = DEFAULT_LANDMARKS if given.get("landmarks") is None else given["landmarks"]
    options = (("landmarks", landmarks), ("perception", given["perception"]))
    return options + ((("lights", lighting),) if lighting not in (None, "on") else ())


def policy_file(options: Maze3DOptions, size: int, episode_length: int) -> str:
    """The file a policy of K landmarks through a perception is saved as, and shipped under (checkpoints/)."""
    return f"{NAME}-k{options.landmarks}-{options.perception}.pt"


def shipped_policy(options: Maze3DOptions, size: int, episode_length: int):
    """The shipped policy (policy and perceptual model) `anl eval maze3d --landmarks K --perception P` runs:
    scan's one, trained at K = 10, for every K (the paper's setting); render-lcn's of each K (known world)."""
    from anl_ti.models.checkpoint import shipped_path

    landmarks = SHIPPED_AT_LANDMARKS.get(options.perception, options.landmarks)
    return shipped_path(policy_file(dataclasses.replace(options, landmarks=landmarks), size, episode_length))


def missing_policy(options: Maze3DOptions, size: int, episode_length: int) -> str:
    return (f"no shipped Maze3D policy sees through --perception {options.perception} at {options.landmarks} "
            f"landmarks ({shipped_policy(options, size, episode_length).name} is not there; shipped: scan, the "
            "paper's setting, and render-lcn, the known world's)")


def frame_bounds(size: int) -> tuple:
    """One observation for Gymnasium: the first-person RGB frame, height x width x 3."""
    camera = Maze3DConfig().camera
    return 0, 255, (camera.height, camera.width, 3), np.uint8


def is_world_list(worlds) -> bool:
    """A reset's worlds of a first-person kind: an EpisodeSet, or a sequence of Worlds."""
    return isinstance(worlds, EpisodeSet) or (
        isinstance(worlds, Sequence) and not isinstance(worlds, str) and all(isinstance(world, World) for world in worlds))


WORLDS_DESCRIPTION = "a list of Worlds or an EpisodeSet (anl_ti.world)"


def gym_spec(landmarks: int = Maze3DOptions.landmarks, textures: str = Maze3DOptions.textures,
             perception: str = DEFAULT_PERCEPTION,
             perception_checkpoint: str | None = Maze3DOptions.perception_checkpoint) -> tuple[EnvSpec, int]:
    """anl/Maze3D-v0's options (Maze3DOptions'); the grid side is the world's."""
    options = Maze3DOptions(landmarks=landmarks, textures=textures, perception=perception,
                            perception_checkpoint=perception_checkpoint)
    return spec(options), GRID_SIZE


Options = Maze3DOptions  # the registry's name for a kind's options


def spec(options: Maze3DOptions) -> EnvSpec:
    return EnvSpec(
        name=NAME,
        make_env=functools.partial(make_maze3d, options),
        test_worlds=functools.partial(test_episodes, options),
        load_worlds=functools.partial(file_episodes, options),
        make_perception=functools.partial(make_perception, options),
        make_filter=Filter3D,
        architecture=architecture_for(options.perception),
        build_policy=functools.partial(ANL3D, perception=options.perception),
        make_trained_updater=functools.partial(trained_updater, options),
        metrics=maze3d_metrics,
        reported_metrics=("acc", "acc_within1"),
        training_worlds=functools.partial(training_episodes, options),
        validation_worlds=functools.partial(validation_episodes, options),
        make_state_features=functools.partial(make_state_features, options),
        figures=(("mean_entropy_final", belief_entropy),),
        teachers=("explore", "aml-slow"),
        policy_reads_observation=False,
        first_person=True,
        line_fields=("landmarks", "textures"),
        default_size=GRID_SIZE,
        fixed_size=True,
        default_episode_length=EPISODE_LENGTH,
        eval_flags=EVAL_FLAGS,
        eval_options=eval_options,
        train_flags=TRAIN_FLAGS,
        train_options=train_options,
        train_defaults=TRAIN_DEFAULTS,
        default_perception=DEFAULT_PERCEPTION,
        policy_file=functools.partial(policy_file, options),
        shipped_policy=functools.partial(shipped_policy, options),
        missing_policy=functools.partial(missing_policy, options),
        table="anl_ti.table3d",
        gym=GymKind("anl/Maze3D-v0", gym_spec, frame_bounds, is_world_list, WORLDS_DESCRIPTION),
        scan_worlds=scan_worlds,
        scan_network=SCAN_NETWORK,
    )
