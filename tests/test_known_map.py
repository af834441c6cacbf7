"""Information settings as types: what each perception receives of the map, and what each result names."""
import gc
import types

import numpy as np
import pytest
import torch

from anl_ti.envs.maze2d import Maze2D, Maze2DConfig
from anl_ti.envs.maze3d import Maze3D, Maze3DConfig
from anl_ti.errors import AnlError
from anl_ti.filters.filter3d import Filter3D
from anl_ti.maze import generate_maze_set
from anl_ti.methods.aml3d import ActiveMarkovLocalization3D
from anl_ti.perception.known_map import KnownWorld, PaperMap, Setting, result_setting
from anl_ti.perception.registry import PERCEPTIONS
from anl_ti.pipeline import PerceptionFilter
from anl_ti.world.maze_world import Lighting, World, WorldConfig
from anl_ti.world.textures import TextureBank
from kernels.raycast import RayCaster, Scenes

TINY = Maze3DConfig(world=WorldConfig(grid_size=12, design_size=5, corridor_cells=3), landmarks=0, design_pool="random")
BATCH = 2
# What the paper's agent is not given: the environment, its worlds (textures, landmarks), scenes, renderer, poses.
HIDDEN = (Maze3D, World, Scenes, RayCaster, TextureBank)


@pytest.fixture(scope="module")
def env():
    env = Maze3D(TINY, BATCH)
    env.reset(seed=3)
    return env


def reachable(root, limit: int = 10_000) -> list:
    """Every object reachable from `root` by references (classes, modules and functions excluded: they reach
    everything the program imported, not what the object was given)."""
    seen, todo, found = set(), [root], []
    while todo and len(found) < limit:
        item = todo.pop()
        if id(item) in seen or isinstance(item, (type, types.ModuleType, types.FunctionType,
                                                 types.BuiltinFunctionType)):
            continue
        seen.add(id(item))
        found.append(item)
        todo.extend(gc.get_referents(item))
    return found


def test_every_perception_declares_its_setting():
    declared = {name: kind.setting for name, kind in PERCEPTIONS.items()}
    assert all(isinstance(setting, Setting) for setting in declared.values())
    assert declared.items() >= {"learned": Setting.PAPER, "hog": Setting.PAPER, "render": Setting.KNOWN_WORLD,
                                "render-lcn": Setting.KNOWN_WORLD}.items()


def test_a_paper_map_has_no_path_to_scenes_renderer_textures_or_poses(env):
    paper = env.known_map(Setting.PAPER)
    assert type(paper) is PaperMap and paper.setting == Setting.PAPER
    for name in ("scenes", "renderer", "render_views", "observed_scenes", "positions", "true_states", "bank",
                 "texture_seed", "__dict__"):
        assert not hasattr(paper, name), name
    with pytest.raises((AttributeError, TypeError)):  # read-only (a frozen dataclass of slots), and no slot for it
        paper.scenes = env.scenes
    assert not [item for item in reachable(paper) if isinstance(item, HIDDEN)]
    # What it is given: the map design, the camera, the lights as the map is known, the memory images.
    assert torch.equal(paper.maps, env.maps) and paper.camera == env.config.camera
    assert all(isinstance(lighting, Lighting) for lighting in paper.lights) and len(paper.lights) == BATCH


def test_the_known_world_can_render_what_the_agent_sees(env):
    world = env.known_map(Setting.KNOWN_WORLD)
    assert isinstance(world, KnownWorld) and isinstance(world, PaperMap) and world.setting == Setting.KNOWN_WORLD
    views = world.render_views(env.positions, env.orientations, np.arange(BATCH))
    assert torch.equal(torch.from_numpy(views), env.render())  # lights on: the frames are the views


def test_the_paper_maps_memory_images_are_the_known_worlds(env):
    paper, world = env.known_map(Setting.PAPER), env.known_map(Setting.KNOWN_WORLD)
    for envs in (None, [1], [1, 0]):
        from_paper, rendered = paper.memory_images(envs), world.memory_images(envs)
        for field in ("images", "poses", "cells", "env"):
            assert torch.equal(getattr(from_paper, field), getattr(rendered, field)), (envs, field)
    with pytest.raises(AnlError, match="environment indices"):
        paper.memory_images([BATCH])


class Spy:
    """A perception of a given setting that keeps the known maps it was handed."""

    def __init__(self, setting: Setting):
        self.setting = setting
        self.received = []

    def begin(self, known) -> None:
        self.received.append(known)

    def likelihood(self, observation, known) -> torch.Tensor:
        self.received.append(known)
        free = (known.maps == 0).to(torch.float32)  # (B, H, W)
        return free.unsqueeze(1).expand(-1, 4, -1, -1).contiguous()


@pytest.mark.parametrize("setting, kind", [(Setting.PAPER, PaperMap), (Setting.KNOWN_WORLD, KnownWorld)])
def test_the_pipeline_hands_a_perception_the_map_of_its_setting(setting, kind):
    env = Maze3D(TINY, BATCH)
    observation = env.reset(seed=4)
    spy = Spy(setting)
    updater = PerceptionFilter(spy, Filter3D())
    assert updater.setting == setting
    belief = updater.reset(env, observation)
    observation, _, _ = env.step(torch.zeros(BATCH, dtype=torch.int32))
    updater.step(belief, torch.zeros(BATCH, dtype=torch.int32), observation, env)
    assert spy.received and all(type(known) is kind for known in spy.received)
    assert not any(known is env for known in spy.received)


def test_maze2d_knows_its_map_designs_only():
    env = Maze2D(Maze2DConfig(size=7), 2)
    env.reset(worlds=generate_maze_set(7, 2, "eller", 0))
    assert torch.equal(env.known_map(Setting.PAPER).maps, env.maps)
    with pytest.raises(AnlError, match="maze2d has no known-world map"):
        env.known_map(Setting.KNOWN_WORLD)


def test_a_result_is_known_world_where_anything_it_saw_through_knew_the_world():
    assert result_setting(Setting.PAPER, Setting.PAPER) == Setting.PAPER
    assert result_setting(Setting.PAPER, Setting.KNOWN_WORLD) == Setting.KNOWN_WORLD
    # AML in 3D plans on views rendered at every hypothesis (known world), unless its perception predicts
    # the states from the map design alone (scan: paper).
    from anl_ti.methods.registry import MethodSpec, build_method

    for perception, setting in (("render-lcn", Setting.KNOWN_WORLD), ("hog", Setting.KNOWN_WORLD),
                                ("scan", Setting.PAPER)):
        method = build_method(MethodSpec("aml-fast", 70, 30, env="maze3d", env_options=(("perception", perception),)))
        assert isinstance(method, ActiveMarkovLocalization3D) and method.setting == setting, perception
    assert str(Setting.KNOWN_WORLD) == "known-world" and f"{Setting.PAPER}" == "paper"
