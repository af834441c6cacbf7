"""The bounds every command checks before it starts work, and the writes that keep outputs valid.

- Ranges of the numeric options (the CLI turns them into click types, so that
  `--help` shows them and they are checked before anything runs).
- Memory: work whose estimate exceeds the machine's available memory
  (/proc/meminfo MemAvailable) is refused up front, the estimate in the message.
- Output paths: checked writable before the work (paired outputs are written
  with `anl_ti.fileio.write_together`).
- JSON: figures that do not exist (NaN, inf) are `null`, never NaN (RFC 8259).
"""
import json
import math
import os
import stat
import tempfile
from pathlib import Path

from anl_ti.errors import AnlError

# Seeds: one rule for NumPy and torch (torch.manual_seed takes at most 64 bits; the
# training workers add rank * a stride to the seed, which stays below 2**64 from here).
SEED_MAX = 2**63 - 1
# Maze2D maps: odd m; the policy's convolutions need m >= 5, and its projection grows as m^2.
MAZE_SIZE_MIN = 5
MAZE_SIZE_MAX = 51
# Training draws (design, start) pairs that the validation set does not hold; 5 x 5 has 4
# designs (112 pairs) and the validation set holds nearly all of them.
TRAIN_SIZE_MIN = 7
EPISODE_LENGTH_MAX = 1000
EPISODE_ID_MAX = 2**63 - 1  # an episode's number keys its generator (SeedSequence spawn key), held in int64
# AML: the planner expands all 3^n_l action sequences of each candidate.
LOOKAHEAD_MAX = 10
MAX_STATES_MAX = 4 * MAZE_SIZE_MAX * MAZE_SIZE_MAX  # every state of the largest map
WORKERS_MAX = 256
VALIDATION_MAX = 10_000  # the validation set is generated in Python, twice this many candidates
LEARNING_RATE_MAX = 1.0
ENTROPY_WEIGHT_MAX = 10.0  # a bonus this large drowns the returns: the policy stays uniform
MINUTES_MAX = 1e6
SCAN_BATCH_MAX = 4096  # frames of one step of anl train-perception: 80 MB of frames
SCAN_WORLDS_MAX = 256  # worlds of one chunk of anl train-perception's data
SCAN_CHUNK_FRAMES_MAX = 65536  # frames of one chunk (worlds x frames per world): 1.3 GB
SCAN_STEPS_MAX = 10**9  # gradient steps of anl train-perception: far past any budget of minutes
TRAIN_STEPS_MAX = 10**12  # environment steps of anl train: years at the fastest rates, and int64 in every counter
EVAL_EVERY_MAX_SECONDS = 1e8
# A distributed run's collectives wait this long for every rank (it must outlast rank 0's validation).
RANK_TIMEOUT_DEFAULT_S = 120.0
RANK_TIMEOUT_MAX_S = 86_400.0
RENDER_BATCH_MAX = 65_536
FILTER3D_BATCH_MAX = 4096  # environments of one batched step: 70 x 70 x 4 beliefs take a few buffers of 320 MB at most

_BYTES_PER_KIB = 1024
_FLOAT_BYTES = 4
_DOUBLE_BYTES = 8
_FRAME_BYTES = 60 * 108 * 3  # one Maze3D RGB frame, uint8
_WORKER_BASE_BYTES = 200 * 2**20  # a spawned training worker's interpreter, torch and Taichi
_CONV_CHANNELS = 16  # the 2D policy's (anl_ti.models.policy2d)
_PROJECTION = 256
_ROLLOUT_STEPS = 20  # steps whose activations a worker keeps for one update (TrainConfig.rollout_steps)
_AML_ELEMENT_BYTES = 32  # per (sequence, candidate) of a planner level: state, observation, masses
_EVAL_BATCH = 1000  # episodes evaluated together (anl_ti.evaluate.DEFAULT_BATCH)
_SMALL_LAYER_PARAMETERS = 20_000  # the policy's embeddings and heads, at most
_EMBEDDING = 8
# Per environment and cell of a rollout step: the belief planes and design in, their gradients, the filter's buffers.
_CELL_FLOATS_PER_STEP = 13
_EVAL_CELL_FLOATS = 6  # per episode and state: two belief buffers, the depths and their index
_EVAL_STEP_DOUBLES = 4  # per episode and step: the random actions and tie-break draws


# ----------------------------------------------------------------------- memory


def available_memory() -> int | None:
    """Bytes the kernel says can be allocated without swapping; None where /proc/meminfo is not there."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * _BYTES_PER_KIB
    except (OSError, ValueError, IndexError):
        return None
    return None


def format_bytes(count: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if count < _BYTES_PER_KIB or unit == "PiB":
            return f"{count:.0f} {unit}" if unit == "B" else f"{count:.1f} {unit}"
        count /= _BYTES_PER_KIB
    raise AssertionError("unreachable")


def check_memory(estimate: float, what: str) -> None:
    """Refuse work whose memory estimate (bytes) exceeds the available memory."""
    available = available_memory()
    if available is not None and estimate > available:
        raise AnlError(f"{what} needs about {format_bytes(estimate)} of memory, "
                       f"more than the {format_bytes(available)} available")


def maze_set_bytes(size: int, count: int) -> int:
    """`anl mazes`: the designs (uint8), their starts, and the float file array built from them (twice)."""
    return count * (size * size + 3 * _DOUBLE_BYTES + 2 * (size * size + 3) * _DOUBLE_BYTES)


def eval_bytes(size: int, episode_length: int, episodes: int) -> int:
    """One batch of Maze2D episodes: beliefs and depth tables, and per-episode random actions over L steps."""
    batch = min(episodes, _EVAL_BATCH)
    states = 4 * size * size
    return batch * (_EVAL_CELL_FLOATS * states * _FLOAT_BYTES + _EVAL_STEP_DOUBLES * episode_length * _DOUBLE_BYTES)


def aml_plan_bytes(lookahead: int, max_states: int, size: int) -> int:
    """The planner's smallest chunk: one environment's 3^n_l sequences of up to n_m candidates."""
    candidates = min(max_states, 4 * size * size)
    return 3**lookahead * candidates * _AML_ELEMENT_BYTES


def policy_parameter_count(size: int, episode_length: int) -> int:
    convolved = max(size - 4, 1)
    return (_CONV_CHANNELS * convolved * convolved * _PROJECTION + _EMBEDDING * (episode_length + size)
            + _SMALL_LAYER_PARAMETERS)


def training_bytes(size: int, episode_length: int, workers: int, envs_per_worker: int) -> int:
    """A3C: the shared model, Adam's two moments, each worker's copy, gradients and one rollout's activations."""
    parameters = policy_parameter_count(size, episode_length) * _FLOAT_BYTES
    activations_per_env = _FLOAT_BYTES * (
        _CELL_FLOATS_PER_STEP * size * size + 2 * _CONV_CHANNELS * (size - 2) ** 2 + 2 * _CONV_CHANNELS * (size - 4) ** 2
    )
    per_worker = _WORKER_BASE_BYTES + 3 * parameters + envs_per_worker * activations_per_env * _ROLLOUT_STEPS
    return 3 * parameters + workers * per_worker


def gym_batch_bytes(size: int, num_envs: int, frames: bool) -> int:
    """The Gymnasium vector env, at least: per environment the updater's belief buffers over its states and,
    first-person, the frame and its copy in the observation."""
    per_env = _EVAL_CELL_FLOATS * 4 * size * size * _FLOAT_BYTES + (2 * _FRAME_BYTES if frames else 0)
    return num_envs * per_env


def frames_bytes(batch: int) -> int:
    """`anl bench render`: the frames of one launch and their poses."""
    return batch * (_FRAME_BYTES + 4 * _DOUBLE_BYTES)


# ------------------------------------------------------------------ output paths


def check_output_path(path: str | Path, what: str = "output") -> None:
    """Fail before any work when `path` could not be written: its folder missing or not writable,
    the path a folder, a device, a FIFO, or a read-only file (replacing one would be silent)."""
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise AnlError(f"{path}: directory {directory} does not exist")
    if path.is_dir():
        raise AnlError(f"{path}: is a directory; the {what} must be a file name")
    if path.exists() or path.is_symlink():
        try:
            mode = path.stat().st_mode
        except OSError as exc:
            raise AnlError(f"{path}: cannot write the {what} here ({exc.strerror})") from None
        if not stat.S_ISREG(mode):
            raise AnlError(f"{path}: not a regular file; the {what} would replace it")
        if not mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH):
            raise AnlError(f"{path}: is read-only; remove it or choose another name for the {what}")
    try:  # the only sure test of a folder's writability is to write there
        handle, probe = tempfile.mkstemp(dir=directory, prefix=f".{path.name}.", suffix=".probe")
    except OSError as exc:
        raise AnlError(f"{path}: cannot write the {what} in {directory} ({exc.strerror})") from None
    os.close(handle)
    os.unlink(probe)


# -------------------------------------------------------------------------- JSON


def finite_or_none(value):
    """`value` with every NaN or infinite float (nested in dicts, lists, tuples) replaced by None."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {key: finite_or_none(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_or_none(item) for item in value]
    return value


def to_json(value) -> str:
    """Valid JSON (RFC 8259): figures that do not exist are null."""
    return json.dumps(finite_or_none(value), allow_nan=False)
