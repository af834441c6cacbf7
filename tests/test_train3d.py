"""Maze3D training through the CLI on tiny budgets: the checkpoint holds policy and perception, the
gradient reaches the perceptual CNN, eval loads it, resume continues; warm starts and bad files;
a policy trained through the fixed `render` perception holds the policy alone and evaluates through it."""
import json

import pytest
import torch
from click.testing import CliRunner

from anl_ti.envs.registry import env_spec
from anl_ti.models.anl3d import ARCHITECTURE, architecture_for, perception_state
from anl_ti.models.checkpoint import PERCEPTION_ARCHITECTURE, save_checkpoint
from anl_ti.models.perception3d import PerceptionCNN
from cli import main

MAZE3D_DEFAULT_PERCEPTION = env_spec("maze3d").default_perception  # what anl train maze3d sees through unless told

pytestmark = pytest.mark.slow  # every test here trains (over 10 s on 2 cores)

TINY = ["-j", "1", "--envs", "2", "--validation", "2", "--eval-every", "600"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    folder = tmp_path_factory.mktemp("train3d")
    start = folder / "start.pt"
    torch.manual_seed(0)
    cnn = PerceptionCNN()
    save_checkpoint(start, {"env": "maze3d", "architecture": PERCEPTION_ARCHITECTURE, "model": cnn.state_dict()})
    path = folder / "tiny.pt"
    result = CliRunner().invoke(main, ["train", "maze3d", *TINY, "--steps", "40", "--perception", "learned",
                                       "--init-perception", str(start),
                                       "-o", str(path), "--json"])
    assert result.exit_code == 0, result.output
    return path, json.loads(result.stdout), cnn.state_dict()


def test_the_checkpoint_holds_policy_and_perception_and_the_cnn_learned(trained):
    path, figures, start = trained
    content = torch.load(path, weights_only=True)
    assert content["env"] == "maze3d" and content["architecture"] == ARCHITECTURE
    assert figures["steps"] >= 40 and content["latest"]["steps"] == figures["steps"]
    latest = perception_state(content["latest"]["model"])
    assert set(latest) == set(start)
    # A3C's gradient moved the warm-started CNN: the policy loss reaches it through the belief.
    moved = [name for name in start if not torch.equal(latest[name], start[name])]
    assert {"conv1.weight", "conv2.weight", "fc.weight"} <= set(moved)


def test_eval_loads_it_and_resume_continues_the_step_count(trained, tmp_path):
    path, figures, _ = trained
    runner = CliRunner()
    evaluated = runner.invoke(main, ["eval", "maze3d", "--checkpoint", str(path), "-n", "2", "--json"])
    assert evaluated.exit_code == 0, evaluated.output
    assert json.loads(evaluated.stdout)["method"] == "anl"
    copy = tmp_path / "resumed.pt"
    copy.write_bytes(path.read_bytes())
    resumed = runner.invoke(main, ["train", "maze3d", *TINY, "--steps", str(figures["steps"] + 20), "-o", str(copy),
                                   "--resume", "--json"])
    assert resumed.exit_code == 0, resumed.output
    assert json.loads(resumed.stdout)["steps"] >= figures["steps"] + 20


@pytest.mark.parametrize("keep", [0, 100, None])
def test_truncated_or_foreign_checkpoints_are_one_line_errors(trained, tmp_path, keep):
    path, _, _ = trained
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint" if keep is None else path.read_bytes()[:keep])
    result = CliRunner().invoke(main, ["eval", "maze3d", "--checkpoint", str(bad), "-n", "2"])
    assert result.exit_code == 2 and result.output.startswith("anl: error:") and result.output.count("\n") == 1


def test_a_maze2d_checkpoint_is_no_maze3d_one():
    from anl_ti.models.checkpoint import CHECKPOINT_DIR

    result = CliRunner().invoke(main, ["eval", "maze3d", "--checkpoint", str(CHECKPOINT_DIR / "maze2d-m7-l15.pt"),
                                       "-n", "2"])
    assert result.exit_code == 2 and "maze2d" in result.output and result.output.count("\n") == 1


def test_options_of_the_other_env_are_refused():
    runner = CliRunner()
    for args in (["train", "maze2d", "--landmarks", "5", "--steps", "10"],
                 ["train", "maze3d", "-m", "7", "--steps", "10"],
                 ["train", "maze3d", "--teacher", "optimal", "--steps", "10"]):
        result = runner.invoke(main, args)
        assert result.exit_code == 2 and result.output.startswith("anl: error:"), (args, result.output)


def test_a_warm_start_phase_runs_first_is_logged_and_not_repeated_on_resume(tmp_path):
    path = tmp_path / "warm.pt"
    runner = CliRunner()
    first = runner.invoke(main, ["train", "maze3d", *TINY, "--perception", "learned", "--warmup-minutes", "0.02",
                                   "--steps", "20", "-o", str(path)])
    assert first.exit_code == 0, first.output
    content = torch.load(path, weights_only=True)
    assert content["latest"]["warmed_up"] is True
    phases = [line.split(",")[0] for line in path.with_suffix(".csv").read_text().splitlines()[1:]]
    assert phases[0] == "warmup" and "a3c" in phases
    # The resumed run keeps the learned perception without being told again.
    resumed = runner.invoke(main, ["train", "maze3d", *TINY, "--warmup-minutes", "0.02", "--steps", "100", "-o",
                                   str(path), "--resume"])
    assert resumed.exit_code == 0, resumed.output
    phases = [line.split(",")[0] for line in path.with_suffix(".csv").read_text().splitlines()[1:]]
    assert phases.count("warmup") == 1


def test_the_committed_warm_start_loads_and_beats_a_uniform_guess():
    """checkpoints/training/maze3d-warmup-perception.pt: -6.31 mean log posterior on 200 validation frames
    (uniform -9.52); on 16 frames of one world it stays well above uniform."""
    import math

    from anl_ti.datasets import load_maze3d_designs
    from anl_ti.models.checkpoint import CHECKPOINT_DIR, load_perception_model
    from anl_ti.train.perception_warmup import score
    from anl_ti.world.test_worlds import test_episode_set

    model = load_perception_model(CHECKPOINT_DIR / "training" / "maze3d-warmup-perception.pt")
    episodes = test_episode_set("seen", 5, load_maze3d_designs("validation").designs[:1], count=16)
    figures = score(model, episodes, 5)
    uniform = -math.log(13_584)
    assert figures["log_posterior"] > uniform + 2.0


def test_a_policy_trained_through_the_default_perception_holds_its_network_and_evaluates_through_it(tmp_path):
    """The default, the paper's `scan`: the policy and the shipped depth-scan network it starts from."""
    from anl_ti.models.anl3d import PERCEPTION_MODULES

    path = tmp_path / "scan.pt"
    runner = CliRunner()
    trained = runner.invoke(main, ["train", "maze3d", *TINY, "--steps", "40", "-o", str(path), "--json"])
    assert trained.exit_code == 0, trained.output
    content = torch.load(path, weights_only=True)
    assert content["architecture"] == architecture_for(MAZE3D_DEFAULT_PERCEPTION) != ARCHITECTURE
    assert content["model"] and bool(perception_state(content["model"])) == (MAZE3D_DEFAULT_PERCEPTION in PERCEPTION_MODULES)
    evaluated = runner.invoke(main, ["eval", "maze3d", "--checkpoint", str(path), "-n", "2", "--json"])
    assert evaluated.exit_code == 0, evaluated.output
    assert json.loads(evaluated.stdout)["perception"] == MAZE3D_DEFAULT_PERCEPTION
    mismatch = runner.invoke(main, ["eval", "maze3d", "--checkpoint", str(path), "--perception", "hog", "-n", "2"])
    assert mismatch.exit_code == 2 and MAZE3D_DEFAULT_PERCEPTION in mismatch.output and mismatch.output.count("\n") == 1


def test_a_warm_start_is_refused_without_a_cnn(tmp_path):
    result = CliRunner().invoke(main, ["train", "maze3d", *TINY, "--steps", "10", "--perception", "render",
                                       "--warmup-minutes", "1", "-o", str(tmp_path / "x.pt")])
    assert result.exit_code == 2 and "render" in result.output and result.output.count("\n") == 1


def test_each_env_kind_has_its_own_step_size_and_entropy_bonus_and_a_given_one_wins():
    from anl_ti.train.a3c import TrainConfig, train_config

    maze2d, maze3d = train_config("maze2d", steps=10), train_config("maze3d", steps=10)
    assert (maze2d.learning_rate, maze2d.entropy_weight) == (TrainConfig.learning_rate, TrainConfig.entropy_weight)
    assert maze3d.learning_rate < maze2d.learning_rate and maze3d.entropy_weight > maze2d.entropy_weight
    assert maze3d.env_options == (("landmarks", 5), ("perception", MAZE3D_DEFAULT_PERCEPTION))
    given = train_config("maze3d", steps=10, learning_rate=0.01, entropy_weight=0.2)
    assert (given.learning_rate, given.entropy_weight) == (0.01, 0.2)


def test_a_training_world_serves_a_few_episodes_then_a_new_one_is_drawn():
    import numpy as np

    from anl_ti.envs.maze3d_spec import EPISODES_PER_WORLD, Maze3DOptions, TrainingEpisodes

    training = TrainingEpisodes(Maze3DOptions(landmarks=5), np.random.default_rng(0))
    draws = [training.draw(2) for _ in range(EPISODES_PER_WORLD + 1)]
    worlds = [draw.worlds[0] for draw in draws]
    assert all(world is worlds[0] for world in worlds[:EPISODES_PER_WORLD])
    assert worlds[EPISODES_PER_WORLD] is not worlds[0]
    # Each draw starts afresh in its world: new starts and a new noise seed.
    assert not np.array_equal(draws[0].starts, draws[1].starts) and draws[0].seed != draws[1].seed
