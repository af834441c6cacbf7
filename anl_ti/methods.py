"""Localization methods by name, as `anl eval --method NAME` picks them."""
from dataclasses import dataclass

from anl_ti.agent import PolicyAgent
from anl_ti.baselines import MarkovLocalization
from anl_ti.checkpoint import default_checkpoint_path, load_policy
from anl_ti.errors import AnlError
from anl_ti.optimal import OptimalConfig, OptimalLocalization


@dataclass(frozen=True)
class MethodSpec:
    """What a method needs to be built: its name and the setting it runs in."""

    name: str
    size: int
    episode_length: int
    checkpoint: str | None = None


def _markov(spec: MethodSpec):
    return MarkovLocalization()


def _anl(spec: MethodSpec):
    path = spec.checkpoint or default_checkpoint_path(spec.size, spec.episode_length)
    if spec.checkpoint is None and not path.exists():
        raise AnlError(f"no shipped checkpoint for m={spec.size} l={spec.episode_length}; pass --checkpoint FILE")
    policy, _ = load_policy(path, spec.size, spec.episode_length)
    return PolicyAgent(policy)


def _optimal(spec: MethodSpec):
    return OptimalLocalization(OptimalConfig())


BUILDERS = {"anl": _anl, "markov": _markov, "optimal": _optimal}


def method_names() -> list[str]:
    return list(BUILDERS)


def build_method(spec: MethodSpec):
    if spec.name not in BUILDERS:
        raise AnlError(f"unknown method '{spec.name}' (choose from {', '.join(BUILDERS)})")
    return BUILDERS[spec.name](spec)
