"""Every shipped checkpoint loads and replays its seeded sample of 50 test episodes to exactly the
accuracy recorded beside it in the manifest (`sample_acc`, measured once by the `sample_command`
listed there and in checkpoints/README.md; evaluation is deterministic, so any change of a figure
fails): Maze2D the first 50 test episodes, Maze3D the 50 episodes of the first test world (seen
textures), the office the first 50 test episodes with the lights on."""
import json

import pytest

from anl_ti.datasets import load_test_set
from anl_ti.envs.registry import env_spec
from anl_ti.envs.maze3d_spec import EPISODE_LENGTH, GRID_SIZE
from anl_ti.evaluate import EvalConfig, evaluate
from anl_ti.methods.anl import PolicyAgent
from anl_ti.models.checkpoint import CHECKPOINT_DIR, checkpoint_perception, load_policy

MANIFEST = CHECKPOINT_DIR / "manifest.json"
EPISODES = 50
MAZE3D_TEST_WORLDS = 20
FIRST_EPISODES = "the first 50 test episodes (seen textures)"  # a Maze3D sample of `anl eval ... -n 50`


def shipped():
    """The manifest's entries; none when it is missing, which `test_the_manifest_exists` reports."""
    return json.loads(MANIFEST.read_text())["checkpoints"] if MANIFEST.exists() else []


def test_the_manifest_exists():
    assert MANIFEST.is_file(), f"{MANIFEST} is missing: no shipped checkpoint would be checked"
    assert shipped(), f"{MANIFEST} lists no checkpoint"


def test_every_checkpoint_file_is_in_the_manifest_and_readme():
    listed = {entry["file"] for entry in shipped()}
    files = {path.name for path in CHECKPOINT_DIR.glob("*.pt")}
    assert files == listed
    readme = (CHECKPOINT_DIR / "README.md").read_text() if files else ""
    assert all(name in readme for name in files)


def maze3d_entries():
    """The Maze3D policies (a perception's own file is checked by its own test below)."""
    return [entry for entry in shipped() if entry.get("env") == "maze3d" and entry.get("kind") != "perception"]


def test_every_checkpoint_names_the_command_that_recorded_its_sample():
    readme = (CHECKPOINT_DIR / "README.md").read_text()
    for entry in shipped():
        assert entry["sample_command"].startswith("anl ") and entry["sample_command"] in readme, entry["file"]
        assert "sample_acc" in entry, entry["file"]


@pytest.mark.slow
@pytest.mark.parametrize("entry", maze3d_entries(), ids=lambda entry: entry["file"])
def test_shipped_maze3d_checkpoint_replays_its_recorded_accuracy(entry):
    path = CHECKPOINT_DIR / entry["file"]
    spec = env_spec("maze3d", landmarks=entry["landmarks"], perception=checkpoint_perception(path))
    policy, _ = load_policy(path, spec, GRID_SIZE, EPISODE_LENGTH)
    # Episode e runs in test world e % 20: every 20th is the first world's 50, one world's views to render;
    # a file whose sample is `anl eval ... -n 50` replays the first 50 episodes instead.
    episodes = spec.test_worlds(GRID_SIZE)
    worlds = episodes[:EPISODES] if entry["sample"] == FIRST_EPISODES else episodes[::MAZE3D_TEST_WORLDS]
    result = evaluate(spec, PolicyAgent(policy), worlds, EvalConfig(EPISODE_LENGTH, EPISODES))
    assert result.acc == entry["sample_acc"]


@pytest.mark.parametrize("entry", [e for e in shipped() if e.get("env", "maze2d") == "maze2d"],
                         ids=lambda entry: entry["file"])
def test_shipped_checkpoint_replays_its_recorded_accuracy(entry):
    spec = env_spec("maze2d")
    policy, content = load_policy(CHECKPOINT_DIR / entry["file"], spec, entry["m"], entry["l"])
    assert content["training"]["steps"] == entry["steps"]
    result = evaluate(spec, PolicyAgent(policy), load_test_set(entry["m"]), EvalConfig(entry["l"], EPISODES))
    assert result.acc == entry["sample_acc"]


@pytest.mark.slow
@pytest.mark.parametrize("entry", [e for e in shipped() if e.get("env") == "office" and e.get("kind") != "perception"],
                         ids=lambda entry: entry["file"])
def test_shipped_office_checkpoint_replays_its_recorded_accuracy(entry):
    path = CHECKPOINT_DIR / entry["file"]
    spec = env_spec("office", lights="on", perception=checkpoint_perception(path))
    policy, _ = load_policy(path, spec, GRID_SIZE, EPISODE_LENGTH)
    result = evaluate(spec, PolicyAgent(policy), spec.test_worlds(GRID_SIZE), EvalConfig(EPISODE_LENGTH, EPISODES))
    assert result.acc == entry["sample_acc"]


def perception_entries():
    return [entry for entry in shipped() if entry.get("kind") == "perception"]


@pytest.mark.slow
@pytest.mark.parametrize("entry", perception_entries(), ids=lambda entry: entry["file"])
def test_shipped_perception_replays_its_recorded_markov_accuracy(entry):
    """The shipped depth-scan network, through `scan`, replays its sample command's Markov accuracy."""
    from click.testing import CliRunner

    from cli import main

    arguments = entry["sample_command"].split()[1:] + ["--json"]
    result = CliRunner().invoke(main, arguments)
    assert result.exit_code == 0, result.output
    assert json.loads(result.output.splitlines()[-1])["acc"] == entry["sample_acc"]
