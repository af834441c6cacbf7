"""Every shipped checkpoint loads and, on 50 test mazes, reaches its recorded accuracy."""
import json
import math

import pytest

from anl_ti.datasets import load_test_set
from anl_ti.envs.registry import env_spec
from anl_ti.evaluate import EvalConfig, evaluate
from anl_ti.methods.anl import PolicyAgent
from anl_ti.models.checkpoint import CHECKPOINT_DIR, load_policy

MANIFEST = CHECKPOINT_DIR / "manifest.json"
EPISODES = 50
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


@pytest.mark.parametrize("entry", shipped(), ids=lambda entry: entry["file"])
def test_shipped_checkpoint_reaches_its_recorded_accuracy(entry):
    spec = env_spec("maze2d")
    policy, content = load_policy(CHECKPOINT_DIR / entry["file"], spec, entry["m"], entry["l"])
    assert content["training"]["steps"] == entry["steps"]
    result = evaluate(spec, PolicyAgent(policy), load_test_set(entry["m"]), EvalConfig(entry["l"], EPISODES))
    recorded = entry["acc"]
    tolerance = max(SIGMAS * math.sqrt(recorded * (1 - recorded) / EPISODES), 1.0 / EPISODES)
    assert abs(result.acc - recorded) <= tolerance
