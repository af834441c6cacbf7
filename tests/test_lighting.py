"""Lighting augmentation and office training: random lighting per episode (seeded, observations only,
the map stays lit), `anl train office` on a tiny budget, `--lighting` refused where it does not apply."""
import json

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from anl_ti.envs.maze3d import Maze3D, Maze3DConfig
from anl_ti.errors import AnlError
from anl_ti.train.a3c import train_config
from anl_ti.world.maze_world import RANDOM_AMBIENT, random_lighting
from anl_ti.world.test_worlds import test_episode_set
from cli import main

BATCH = 6


def test_random_lighting_is_seeded_and_varies():
    world = test_episode_set("seen", 5, count=1).worlds[0]
    first = [random_lighting(world, np.random.default_rng(seed)) for seed in range(40)]
    again = [random_lighting(world, np.random.default_rng(seed)) for seed in range(40)]
    assert all(a.ambient == b.ambient and np.array_equal(a.lights, b.lights) for a, b in zip(first, again))
    ambients = np.array([lighting.ambient for lighting in first])
    assert RANDOM_AMBIENT[0] <= ambients.min() < ambients.max() <= RANDOM_AMBIENT[1]
    counts = np.array([len(lighting.lights) for lighting in first])
    assert (counts == 0).any() and (counts > 0).any()  # point lights on in some episodes, off in others
    for lighting in first:  # every light at a free cell's centre
        cells = np.floor(lighting.lights[:, :2]).astype(int)
        assert np.all(world.occupancy[cells[:, 0], cells[:, 1]] == 0)


def test_random_lights_change_the_observations_only():
    episodes = test_episode_set("seen", 5, count=BATCH)
    lit, varied = Maze3D(Maze3DConfig(), BATCH), Maze3D(Maze3DConfig(lights="random"), BATCH)
    lit_frames, varied_frames = lit.reset(worlds=episodes), varied.reset(worlds=episodes)
    assert np.array_equal(lit.positions, varied.positions)  # the starts and the geometry are the same
    brightness = varied_frames.float().mean(dim=(1, 2, 3)) / lit_frames.float().mean(dim=(1, 2, 3))
    assert len(set(np.round(brightness.numpy(), 3))) == BATCH  # each episode lit its own way
    assert torch.equal(lit.memory_images(envs=[0]).images, varied.memory_images(envs=[0]).images)
    again = Maze3D(Maze3DConfig(lights="random"), BATCH)
    assert torch.equal(again.reset(worlds=episodes), varied_frames)  # same seed, same lighting


def test_lighting_random_reaches_the_training_env_of_maze3d_only():
    config = train_config("maze3d", lighting="random", steps=10, output="x.pt", perception="hog")
    assert dict(config.env_options)["lights"] == "random"
    assert "lights" not in dict(train_config("maze3d", steps=10, output="x.pt", perception="hog").env_options)
    office = train_config("office", steps=10, perception="hog")
    assert dict(office.env_options) == {"lights": "on", "perception": "hog"}
    assert office.output == "office-hog.pt"  # in the current directory, as every default output
    for env, options in (("office", {"lighting": "random"}), ("maze2d", {"lighting": "random"}),
                         ("office", {"landmarks": 5}), ("maze3d", {"lighting": "off"})):
        with pytest.raises(AnlError):
            train_config(env, steps=10, output="x.pt", **options)


@pytest.mark.slow
def test_train_office_on_a_tiny_budget_and_evaluate_its_checkpoint(tmp_path):
    path = tmp_path / "office.pt"
    runner = CliRunner()
    trained = runner.invoke(main, ["train", "office", "-j", "1", "--envs", "2", "--steps", "40", "--validation", "2",
                                   "--eval-every", "600", "--perception", "hog", "-o", str(path), "--json"])
    assert trained.exit_code == 0, trained.output
    assert json.loads(trained.stdout)["env"] == "office"
    content = torch.load(path, weights_only=True)
    assert (content["env"], content["architecture"]) == ("office", "anl3d-hog")
    evaluated = runner.invoke(main, ["eval", "office", "--checkpoint", str(path), "--lights", "off", "-n", "2", "--json"])
    assert evaluated.exit_code == 0, evaluated.output
    assert json.loads(evaluated.stdout)["perception"] == "hog"
    bad = runner.invoke(main, ["train", "office", "--lighting", "random", "--steps", "5", "-o", str(tmp_path / "x.pt")])
    assert bad.exit_code == 2 and len(bad.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_fine_tuning_starts_from_the_maze3d_checkpoint(tmp_path):
    from anl_ti.models.anl3d import ANL3D, architecture_for
    from anl_ti.models.checkpoint import save_checkpoint
    from anl_ti.train.a3c import _Run

    torch.manual_seed(1)
    source = ANL3D(70, 30, perception="render").state_dict()
    path = tmp_path / "maze3d.pt"
    save_checkpoint(path, {"env": "maze3d", "architecture": architecture_for("render"), "size": 70,
                           "episode_length": 30, "model": source})
    config = train_config("office", perception="render", steps=10, output=str(tmp_path / "office.pt"),
                          init_policy=str(path))
    started = _Run(config).shared.state_dict()
    assert all(torch.equal(started[name], source[name]) for name in source)
    fresh = _Run(train_config("office", perception="render", steps=10, output=str(tmp_path / "other.pt")))
    assert not all(torch.equal(fresh.shared.state_dict()[name], source[name]) for name in source)
    wrong = train_config("office", perception="hog", steps=10, output=str(tmp_path / "x.pt"), init_policy=str(path))
    with pytest.raises(AnlError, match="anl3d-render"):
        _Run(wrong)  # a render-trained policy cannot start a hog one


@pytest.mark.parametrize("args, message", [
    (["-o", "x.pt"], "are for --fine-tune"),
    (["--fine-tune", "1", "-o", "existing.pt"], "existing.pt exists"),
    (["--fine-tune", "0"], "0<x<="),
])
def test_fine_tune_options_are_checked_before_any_work(tmp_path, monkeypatch, args, message):
    from anl_ti.models.anl3d import ANL3D, architecture_for
    from anl_ti.models.checkpoint import save_checkpoint

    monkeypatch.chdir(tmp_path)
    (tmp_path / "existing.pt").write_bytes(b"")
    save_checkpoint(tmp_path / "maze3d.pt", {"env": "maze3d", "architecture": architecture_for("hog"), "size": 70,
                                              "episode_length": 30, "model": ANL3D(70, 30, perception="hog").state_dict()})
    result = CliRunner().invoke(main, ["transfer", "maze3d-to-office", "--checkpoint", "maze3d.pt", *args])
    assert result.exit_code == 2 and message in result.stderr and len(result.stderr.strip().splitlines()) == 1
