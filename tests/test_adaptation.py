"""Adapting the depth-scan network to a world on its memory images (anl_ti/perception/adaptation.py) and
the scan perception through the adapted strip layers."""
import numpy as np
import pytest
import torch

from anl_ti.envs.maze3d import Maze3D, Maze3DConfig
from anl_ti.errors import AnlError
from anl_ti.models.checkpoint import load_perception_model
from anl_ti.models.depth_scan import SCAN_RAYS, DepthScanCNN, read_strips
from anl_ti.perception import scan as scan_module
from anl_ti.perception.adaptation import AdaptationConfig, adapt_strips
from anl_ti.perception.known_map import Setting
from anl_ti.perception.scan import ScanPerception
from anl_ti.runtime import init_taichi
from anl_ti.train.depth_scan import true_scans
from anl_ti.world.episodes import random_start
from anl_ti.world.views import render_poses

SHIPPED_NETWORK = "checkpoints/maze3d-depth-scan.pt"
FEW_STEPS = AdaptationConfig(steps=3, images=16)


@pytest.fixture(scope="module", autouse=True)
def taichi():
    init_taichi()


def one_world(textures: str, seed: int = 0) -> Maze3D:
    env = Maze3D(Maze3DConfig(landmarks=5, textures=textures), 1)
    env.reset(seed=seed)
    return env


def memory_truth(env: Maze3D) -> tuple[torch.Tensor, torch.Tensor]:
    """The world's memory images and the true log-depth scans at their poses."""
    memory = env.memory_images()
    poses = memory.poses.numpy().astype(np.float64)
    depth = true_scans(env, poses[:, :2], poses[:, 2].astype(np.int64), np.zeros(len(poses), dtype=np.int64), SCAN_RAYS)
    return memory.images, torch.from_numpy(np.log(depth))


def frames_at_random_poses(env: Maze3D, count: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    rng = np.random.default_rng(seed)
    positions, orientations = np.empty((count, 2)), np.empty(count, dtype=np.int64)
    for n in range(count):
        positions[n], orientations[n] = random_start(env.worlds[0], env.config.agent_radius, rng)
    frames = torch.empty(count, env.config.camera.height, env.config.camera.width, 3, dtype=torch.uint8)
    env.renderer.render(render_poses(positions, orientations), env.observed_scenes,
                        world_index=np.zeros(count, dtype=np.int32), out=frames)
    depth = true_scans(env, positions, orientations, np.zeros(count, dtype=np.int64), SCAN_RAYS)
    return frames, torch.from_numpy(np.log(depth))


def test_adapting_on_the_memory_images_lowers_the_error_at_other_poses_of_the_world():
    model = load_perception_model(SHIPPED_NETWORK, "scan")
    env = one_world("unseen")
    images, truth = memory_truth(env)
    spread = torch.linspace(0, len(images) - 1, AdaptationConfig().images).round().long()
    strips = adapt_strips(model, images[spread], truth[spread], AdaptationConfig())
    frames, frame_truth = frames_at_random_poses(env, 128, seed=1)  # not the memory images' poses
    with torch.no_grad():
        features = model.strip_features(frames)
        before = (read_strips(model.strips, features)[0] - frame_truth).abs().mean()
        after = (read_strips(strips, features)[0] - frame_truth).abs().mean()
    assert after < 0.8 * before


def test_adaptation_leaves_the_network_alone_and_repeats_exactly():
    model = DepthScanCNN()
    env = one_world("seen", seed=3)
    images, truth = memory_truth(env)
    original = {name: value.clone() for name, value in model.state_dict().items()}
    first = adapt_strips(model, images[:16], truth[:16], FEW_STEPS)
    second = adapt_strips(model, images[:16], truth[:16], FEW_STEPS)
    assert all(torch.equal(original[name], value) for name, value in model.state_dict().items())
    assert all(torch.equal(a, b) for a, b in zip(first.state_dict().values(), second.state_dict().values()))
    assert any(not torch.equal(a, b) for a, b in zip(first.state_dict().values(), model.strips.state_dict().values()))
    assert not any(parameter.requires_grad for parameter in first.parameters())


def test_the_perception_reads_depths_through_each_worlds_strips_and_keeps_the_networks_uncertainty():
    env = Maze3D(Maze3DConfig(landmarks=5), 2)
    frames = env.reset(seed=4)
    known = env.known_map(Setting.PAPER)
    model = DepthScanCNN()
    perception = ScanPerception(model, appearance_weight=0.0, adaptation=FEW_STEPS)
    perception.begin(known)
    assert len(perception.strips) == 2 and perception.strips[0] is not perception.strips[1]
    log_depth, log_std = perception.predict(frames, perception.world)
    with torch.no_grad():
        features = model.strip_features(frames)
        own_depth, own_std = read_strips(model.strips, features)
        for b in range(2):
            adapted = read_strips(perception.strips[int(perception.world[b])], features[b:b + 1])[0]
            assert torch.allclose(log_depth[b], adapted[0])
    assert not torch.allclose(log_depth, own_depth)
    assert torch.equal(log_std, own_std)


def test_a_world_seen_again_is_adapted_once(monkeypatch):
    calls = []

    def counting(*args):
        calls.append(1)
        return adapt_strips(*args)

    monkeypatch.setattr(scan_module, "adapt_strips", counting)
    env = Maze3D(Maze3DConfig(landmarks=5), 2)
    env.reset(seed=5)
    perception = ScanPerception(DepthScanCNN(), appearance_weight=0.0, adaptation=FEW_STEPS)
    perception.begin(env.known_map(Setting.PAPER))
    assert len(calls) == 2
    first = list(perception.strips)
    perception.begin(env.known_map(Setting.PAPER))  # the same worlds: a training world serves several draws
    assert len(calls) == 2 and all(a is b for a, b in zip(first, perception.strips))
    env.reset(seed=6)
    perception.begin(env.known_map(Setting.PAPER))
    assert len(calls) == 4


def test_without_adaptation_every_world_reads_through_the_network():
    env = Maze3D(Maze3DConfig(landmarks=5), 2)
    env.reset(seed=7)
    model = DepthScanCNN()
    perception = ScanPerception(model, appearance_weight=0.0, adaptation=None)
    perception.begin(env.known_map(Setting.PAPER))
    assert all(strips is model.strips for strips in perception.strips)


@pytest.mark.parametrize("options, message", [({"steps": 0}, "at least one step"), ({"images": 0}, "one image"),
                                              ({"learning_rate": 0.0}, "must be positive")])
def test_a_bad_adaptation_config_gets_a_one_line_error(options, message):
    with pytest.raises(AnlError, match=message):
        AdaptationConfig(**options)


@pytest.mark.parametrize("env, images", [("maze3d", 64), ("office", 256)])
def test_each_env_kind_adapts_on_its_own_share_of_memory_images(env, images):
    """Maze3D adapts to each of a column's 20 worlds on 64 memory images; the office, one world of rooms
    adapted to once for all its episodes, on 256 (its spec's SCAN_ADAPTATION)."""
    from anl_ti.envs.registry import env_spec
    from anl_ti.models.anl3d import ANL3D

    spec = env_spec(env, perception="scan")
    perception = spec.make_perception()
    assert perception.adaptation.images == images
    assert spec.updater_for(ANL3D(70, 30, perception="scan")).perception.adaptation.images == images
    # AML's world model is built through the env kind's own network too (the office's, not the Maze3D one).
    shipped = load_perception_model(f"checkpoints/{spec.scan_network}", "scan").state_dict()
    for model in (perception.model, spec.make_state_features().build.__self__.model):
        assert all(torch.equal(value, shipped[key]) for key, value in model.state_dict().items())
