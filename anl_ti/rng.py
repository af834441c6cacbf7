"""Counter-based random numbers per episode: episode k's draws depend only on
(seed, k, stream), never on how episodes are batched, and a whole batch is
drawn in a few vectorised NumPy operations."""
import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX_1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX_2 = np.uint64(0x94D049BB133111EB)
_MANTISSA_SHIFT = np.uint64(11)
_TO_UNIT = 2.0**-53


def _splitmix64(x: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):
        z = x + _GOLDEN
        z = (z ^ (z >> np.uint64(30))) * _MIX_1
        z = (z ^ (z >> np.uint64(27))) * _MIX_2
        return z ^ (z >> np.uint64(31))


def episode_uniforms(seed: int, episode_ids: np.ndarray, count: int, stream: int = 0) -> np.ndarray:
    """(B, count) uniforms in [0, 1) for the episodes `episode_ids` (B,)."""
    key = _splitmix64(np.uint64(seed % 2**64) ^ _splitmix64(np.uint64(stream)))
    per_episode = _splitmix64(key ^ np.asarray(episode_ids, dtype=np.uint64))  # (B,)
    counters = per_episode[:, None] + np.arange(count, dtype=np.uint64)[None, :]  # (B, count)
    return (_splitmix64(counters) >> _MANTISSA_SHIFT).astype(np.float64) * _TO_UNIT


def episode_integers(seed: int, episode_ids: np.ndarray, count: int, high: int, stream: int = 0) -> np.ndarray:
    """(B, count) integers in [0, high)."""
    return np.minimum((episode_uniforms(seed, episode_ids, count, stream) * high).astype(np.int64), high - 1)
