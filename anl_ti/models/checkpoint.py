"""Policy checkpoints: this project's format and the original release's bare state dicts.

This project's file is a dict (read with `torch.load(weights_only=True)`):
  format "anl-ti/policy", version 2, env (the spec's name, e.g. "maze2d"),
  architecture (e.g. "policy2d"), size, episode_length,
  model       the best policy's state dict (by validation accuracy),
  training    {steps, seconds, best_validation_acc, ...} figures,
  latest      {model, optimizer, steps, seconds, imitated}: where training stopped, for --resume.
Files of version 1 (format "anl-ti/policy2d", no env nor architecture) and
the original release's bare state dicts are Maze2D Policy2D ones; both read
as version 2.
"""
import io
from pathlib import Path
from typing import Any, Callable, Protocol

import torch

from anl_ti.errors import AnlError
from anl_ti.fileio import atomic_write, check_input_file

FORMAT = "anl-ti/policy"
VERSION = 2
# Before the format named its env and architecture, every file was this one's.
LEGACY_FORMAT, LEGACY_VERSION = "anl-ti/policy2d", 1
LEGACY_ENV, LEGACY_ARCHITECTURE = "maze2d", "policy2d"
CHECKPOINT_DIR = Path(__file__).resolve().parents[2] / "checkpoints"


class PolicyKind(Protocol):
    """What a checkpoint is checked against and built by: an env spec's policy fields (anl_ti.envs.specs.EnvSpec),
    named here so that this module, below the envs, imports none."""

    name: str
    architecture: str
    build_policy: Callable[[int, int], torch.nn.Module]
    policy_envs: tuple[str, ...]
    policy_builders: tuple[tuple[str, Callable[[int, int], Any]], ...]


# The original release's Policy2D state dict.
POLICY_KEYS = (
    "policy_conv1.weight", "policy_conv1.bias", "policy_conv2.weight", "policy_conv2.bias",
    "proj_layer.weight", "proj_layer.bias", "action_emb_layer.weight", "depth_emb_layer.weight",
    "time_emb_layer.weight", "critic_linear.weight", "critic_linear.bias", "actor_linear.weight", "actor_linear.bias",
)


def shipped_path(name: str) -> Path:
    """A shipped file of checkpoints/ by name (each env spec names its own: `EnvSpec.shipped_policy`)."""
    return CHECKPOINT_DIR / name


def save_checkpoint(path: str | Path, payload: dict) -> None:
    """Write `payload` (env, architecture, size, episode_length, model, ...) in this format, atomically."""
    atomic_write(path, lambda f: f.write(checkpoint_bytes(payload)))


def checkpoint_bytes(payload: dict) -> bytes:
    """The file's bytes, for writing it together with another file (`anl_ti.fileio.write_together`)."""
    buffer = io.BytesIO()
    torch.save({"format": FORMAT, "version": VERSION, **payload}, buffer)
    return buffer.getvalue()


# How the files torch.load reads begin: a zip archive (torch.save since 1.6) or a bare pickle (older).
_ZIP_MAGIC = b"PK\x03\x04"
_PICKLE_PROTOCOL = 0x80
_NPY_MAGIC = b"\x93NUMPY"


def _check_kind(source: str, head: bytes) -> None:
    if head.startswith(_NPY_MAGIC):
        raise AnlError(f"{source}: a NumPy .npy array, not a checkpoint (a maze file goes to --mazes)")
    if not (head.startswith(_ZIP_MAGIC) or head[:1] == bytes([_PICKLE_PROTOCOL])):
        kind = "it is empty" if not head else "not a PyTorch file: a text file or another format"
        raise AnlError(f"{source}: not a readable checkpoint ({kind}); a checkpoint is written by torch.save")


def _check_finite(source: str, state: dict) -> None:
    for key, value in state.items():
        if not isinstance(value, torch.Tensor):
            raise AnlError(f"{source}: weight {key} is a {type(value).__name__}, not a tensor")
        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            raise AnlError(f"{source}: weight {key} has non-finite values (NaN or infinity)")


def read_checkpoint(path: str | Path) -> dict:
    """The file as a dict of this format's version; older files and bare original state dicts are converted."""
    source = str(path)
    check_input_file(path, "checkpoint")
    with open(path, "rb") as f:
        _check_kind(source, f.read(len(_NPY_MAGIC)))
    try:
        content = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch.load raises many types on a damaged file; all mean "unreadable"
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise AnlError(f"{source}: not a readable checkpoint ({reason})") from None
    if not isinstance(content, dict):
        raise AnlError(f"{source}: not a checkpoint (a {type(content).__name__}, expected a dict)")
    legacy = {"format": FORMAT, "version": VERSION, "env": LEGACY_ENV, "architecture": LEGACY_ARCHITECTURE}
    if content.get("format") in (FORMAT, LEGACY_FORMAT):
        expected = VERSION if content["format"] == FORMAT else LEGACY_VERSION
        if content.get("version") != expected:
            raise AnlError(f"{source}: unsupported checkpoint version {content.get('version')}")
        if not isinstance(content.get("model"), dict):
            raise AnlError(f"{source}: has no 'model' (the policy's weights)")
        _check_finite(source, content["model"])
        return content if content["format"] == FORMAT else {**content, **legacy}
    if all(key in content for key in POLICY_KEYS):
        model = {key: content[key] for key in POLICY_KEYS}
        _check_finite(source, model)
        size = model["depth_emb_layer.weight"].shape[0]
        episode_length = model["time_emb_layer.weight"].shape[0] - 1
        return {**legacy, "size": size, "episode_length": episode_length, "model": model}
    raise AnlError(f"{source}: not an anl-ti checkpoint nor an original-layout state dict")


def check_setting(content: dict, spec: PolicyKind, size: int, episode_length: int, source: str,
                  exact: bool = True) -> None:
    """Fail unless `content` was trained for this env (or one whose policies it runs), architecture and setting;
    `exact=False` accepts any architecture the spec can build (`EnvSpec.policy_builders`)."""
    architectures = (spec.architecture,) if exact else (spec.architecture, *dict(spec.policy_builders))
    envs = (spec.name, *spec.policy_envs)
    if content.get("env") not in envs:
        raise AnlError(f"{source}: trained on {content.get('env')}, but {spec.name} runs checkpoints trained on "
                       f"{' or '.join(envs)} only")
    if content.get("architecture") not in architectures:
        raise AnlError(
            f"{source}: a {content.get('env')} {content.get('architecture')} checkpoint, "
            f"but {spec.name} runs {spec.architecture}"
        )
    if (content.get("size"), content.get("episode_length")) != (size, episode_length):
        raise AnlError(
            f"{source}: trained for m={content.get('size')} l={content.get('episode_length')}, "
            f"but m={size} l={episode_length} was asked"
        )


def policy_from_state(state: dict, spec: PolicyKind, size: int, episode_length: int, source: str,
                      architecture: str | None = None) -> torch.nn.Module:
    """A policy of `architecture` (default the spec's) holding `state`."""
    policy = dict(spec.policy_builders).get(architecture, spec.build_policy)(size, episode_length)
    try:
        policy.load_state_dict(state)
    except (RuntimeError, KeyError) as exc:
        first = str(exc).strip().splitlines()[0]
        raise AnlError(f"{source}: the weights do not fit a {size}x{size}, L={episode_length} policy ({first})") from None
    return policy


def load_policy(path: str | Path, spec: PolicyKind, size: int, episode_length: int,
                exact: bool = False) -> tuple[torch.nn.Module, dict]:
    """The best policy in `path`, checked against the setting it is asked to run: of any architecture the
    spec builds, or only of the spec's own with `exact` (a training run's start)."""
    content = read_checkpoint(path)
    check_setting(content, spec, size, episode_length, str(path), exact)
    policy = policy_from_state(content["model"], spec, size, episode_length, str(path), content["architecture"])
    policy.eval()
    return policy, content


PERCEPTION_ARCHITECTURE = "perception3d"  # a file of the perceptual CNN alone (a warm start)
SCAN_ARCHITECTURE = "depth-scan"  # a file of the depth-scan network alone (anl_ti/train/depth_scan.py)


def shipped_perception_path(perception: str, scan_network: str) -> Path | None:
    """The shipped weights of a perception that has them (`scan`: the depth-scan network `scan_network`, the
    env kind's own: EnvSpec.scan_network); None where none is shipped (`learned`)."""
    return CHECKPOINT_DIR / scan_network if perception == "scan" else None


def load_perception_model(path: str | Path, perception: str = "learned"):
    """The weights of a perception that has them (`learned`: the perceptual CNN; `scan`: the depth-scan
    network) from an ANL checkpoint that sees through it (its model's `perception.` weights) or from a
    file of that network alone (a warm start, a supervised run)."""
    from anl_ti.models.anl3d import PERCEPTION_MODULES, architecture_for, perception_state

    alone = {"learned": PERCEPTION_ARCHITECTURE, "scan": SCAN_ARCHITECTURE}[perception]
    content = read_checkpoint(path)
    architecture = content.get("architecture")
    if architecture not in (architecture_for(perception), alone):
        raise AnlError(f"{path}: a {content.get('env')} {architecture} checkpoint holds no {perception} perception; "
                       f"it needs an {architecture_for(perception)} (or {alone}) one")
    state = content["model"] if architecture == alone else perception_state(content["model"])
    model = PERCEPTION_MODULES[perception]()
    try:
        model.load_state_dict(state)
    except (RuntimeError, KeyError) as exc:
        raise AnlError(f"{path}: the perceptual weights do not fit ({str(exc).strip().splitlines()[0]})") from None
    model.eval()
    return model


def shipped_weights(source: str | Path, output: str | Path, perception_file: str | Path | None = None) -> dict:
    """Write `source`'s best model alone to `output` (weights only: no optimizer, no training state), its
    perception's weights set to those of `perception_file` if given (a policy trained through an earlier
    network of the same perception, shipped beside the newer one). Returns the written training figures."""
    from anl_ti.models.anl3d import PERCEPTION_PREFIX, perception_of

    content = read_checkpoint(source)
    model = dict(content["model"])
    if perception_file is not None:
        perception = perception_of(content.get("architecture", ""))
        if perception is None or not any(key.startswith(PERCEPTION_PREFIX) for key in model):
            raise AnlError(f"{source}: a {content.get('architecture')} checkpoint holds no perception to replace")
        weights = load_perception_model(perception_file, perception).state_dict()
        model.update({PERCEPTION_PREFIX + key: value for key, value in weights.items()})
    training = {**content.get("training", {}), **({"perception_from": str(perception_file)} if perception_file else {})}
    kept = {key: value for key, value in content.items() if key not in ("latest", "format", "version")}
    save_checkpoint(output, {**kept, "model": model, "training": training})
    return training


def checkpoint_perception(path: str | Path) -> str:
    """The perception a first-person (Maze3D, office) ANL checkpoint's policy was trained through (scan, render-lcn,
    ...): its architecture names it."""
    from anl_ti.models.anl3d import ARCHITECTURE as ANL3D_ARCHITECTURE, perception_of

    content = read_checkpoint(path)
    perception = perception_of(content.get("architecture", ""))
    if perception is None:
        raise AnlError(f"{path}: trained on {content.get('env')} ({content.get('architecture')}), but an "
                       f"{ANL3D_ARCHITECTURE} checkpoint (a first-person policy) is needed here")
    return perception
