"""Every shipped checkpoint loads and, on 50 test mazes, reaches its recorded accuracy."""
import json
import math
from pathlib import Path

import pytest

from anl_ti.datasets import load_test_set
from anl_ti.evaluate import EvalConfig, evaluate_maze2d
from anl_ti.methods.anl import PolicyAgent
from anl_ti.models.checkpoint import CHECKPOINT_DIR, load_policy

MANIFEST = CHECKPOINT_DIR / "manifest.json"
EPISODES = 50
SIGMAS = 3.0


def shipped():
    return json.loads(MANIFEST.read_text())["checkpoints"] if MANIFEST.exists() else []


def test_every_checkpoint_file_is_in_the_manifest_and_readme():
    listed = {entry["file"] for entry in shipped()}
    files = {path.name for path in CHECKPOINT_DIR.glob("*.pt")}
    assert files == listed
    readme = (CHECKPOINT_DIR / "README.md").read_text() if files else ""
    assert all(name in readme for name in files)


@pytest.mark.parametrize("entry", shipped(), ids=lambda entry: entry["file"])
def test_shipped_checkpoint_reaches_its_recorded_accuracy(entry):
    policy, content = load_policy(CHECKPOINT_DIR / entry["file"], entry["m"], entry["l"])
    assert content["training"]["steps"] == entry["steps"]
    result = evaluate_maze2d(PolicyAgent(policy), load_test_set(entry["m"]), EvalConfig(entry["l"], EPISODES))
    recorded = entry["acc"]
    tolerance = max(SIGMAS * math.sqrt(recorded * (1 - recorded) / EPISODES), 1.0 / EPISODES)
    assert abs(result.acc - recorded) <= tolerance
