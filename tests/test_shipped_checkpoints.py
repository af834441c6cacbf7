"""Every shipped checkpoint loads and, on 50 test episodes, reaches its recorded accuracy (Maze2D: the
figure of 1000 episodes; Maze3D: the figure of the same 50 episodes, those of the first test world,
recorded in the manifest as `sample_acc` beside the 1000-episode figures; the office: the first 50
test episodes, lights on, likewise)."""
import json
import math

import pytest

from anl_ti.datasets import load_test_set
from anl_ti.envs.registry import env_spec
from anl_ti.envs.maze3d_spec import GRID_SIZE
from anl_ti.evaluate import MAZE3D_EPISODE_LENGTH, EvalConfig, evaluate
from anl_ti.methods.anl import PolicyAgent
from anl_ti.models.checkpoint import CHECKPOINT_DIR, checkpoint_perception, load_policy

MANIFEST = CHECKPOINT_DIR / "manifest.json"
EPISODES = 50
MAZE3D_TEST_WORLDS = 20
SIGMAS = 3.0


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


def _within_sampling_error(measured: float, recorded: float) -> bool:
    tolerance = max(SIGMAS * math.sqrt(recorded * (1 - recorded) / EPISODES), 1.0 / EPISODES)
    return abs(measured - recorded) <= tolerance


def maze3d_entries():
    return [entry for entry in shipped() if entry.get("env") == "maze3d"]


@pytest.mark.parametrize("entry", maze3d_entries(), ids=lambda entry: entry["file"])
def test_shipped_maze3d_checkpoint_reaches_its_recorded_accuracy(entry):
    path = CHECKPOINT_DIR / entry["file"]
    spec = env_spec("maze3d", landmarks=entry["landmarks"], perception=checkpoint_perception(path))
    policy, _ = load_policy(path, spec, GRID_SIZE, MAZE3D_EPISODE_LENGTH)
    # Episode e runs in test world e % 20: every 20th is the first world's 50, one world's views to render.
    worlds = spec.test_worlds(GRID_SIZE)[::MAZE3D_TEST_WORLDS]
    result = evaluate(spec, PolicyAgent(policy), worlds, EvalConfig(MAZE3D_EPISODE_LENGTH, EPISODES))
    assert _within_sampling_error(result.acc, entry["sample_acc"])


@pytest.mark.parametrize("entry", [e for e in shipped() if e.get("env", "maze2d") == "maze2d"],
                         ids=lambda entry: entry["file"])
def test_shipped_checkpoint_reaches_its_recorded_accuracy(entry):
    spec = env_spec("maze2d")
    policy, content = load_policy(CHECKPOINT_DIR / entry["file"], spec, entry["m"], entry["l"])
    assert content["training"]["steps"] == entry["steps"]
    result = evaluate(spec, PolicyAgent(policy), load_test_set(entry["m"]), EvalConfig(entry["l"], EPISODES))
    assert _within_sampling_error(result.acc, entry["acc"])


@pytest.mark.parametrize("entry", [e for e in shipped() if e.get("env") == "office"], ids=lambda entry: entry["file"])
def test_shipped_office_checkpoint_reaches_its_recorded_accuracy(entry):
    path = CHECKPOINT_DIR / entry["file"]
    spec = env_spec("office", lights="on", perception=checkpoint_perception(path))
    policy, _ = load_policy(path, spec, GRID_SIZE, MAZE3D_EPISODE_LENGTH)
    result = evaluate(spec, PolicyAgent(policy), spec.test_worlds(GRID_SIZE), EvalConfig(MAZE3D_EPISODE_LENGTH, EPISODES))
    assert _within_sampling_error(result.acc, entry["sample_acc"])
