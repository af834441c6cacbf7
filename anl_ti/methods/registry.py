"""Localization methods by name, as `anl eval --method NAME` picks them."""
from dataclasses import dataclass, replace

from anl_ti.envs.registry import env_spec
from anl_ti.errors import AnlError
from anl_ti.methods.aml import AML_FAST, AML_SLOW, ActiveMarkovLocalization
from anl_ti.methods.anl import PolicyAgent
from anl_ti.methods.markov import MarkovLocalization
from anl_ti.methods.optimal_batch import OptimalConfig, OptimalLocalization
from anl_ti.models.checkpoint import default_checkpoint_path, load_policy


@dataclass(frozen=True)
class MethodSpec:
    """What a method needs to be built: its name and the setting it runs in."""

    name: str
    size: int
    episode_length: int
    checkpoint: str | None = None
    # Generalised AML (--method aml only; unset ones take AML (Fast)'s values).
    lookahead: int | None = None
    greedy: int | None = None
    max_states: int | None = None
    ties: str | None = None
    env: str = "maze2d"  # the environment kind, for a policy's checkpoint

    def aml_parameters(self) -> dict:
        given = {"lookahead": self.lookahead, "greedy": self.greedy, "max_states": self.max_states, "ties": self.ties}
        return {key: value for key, value in given.items() if value is not None}


def _markov(spec: MethodSpec):
    return MarkovLocalization()


def _anl(spec: MethodSpec):
    path = spec.checkpoint or default_checkpoint_path(spec.env, spec.size, spec.episode_length)
    if spec.checkpoint is None and not path.exists():
        raise AnlError(f"no shipped checkpoint for m={spec.size} l={spec.episode_length}; pass --checkpoint FILE")
    policy, _ = load_policy(path, env_spec(spec.env), spec.size, spec.episode_length)
    return PolicyAgent(policy)


def _aml(spec: MethodSpec):
    return ActiveMarkovLocalization(replace(AML_FAST, **spec.aml_parameters()), spec.name)


def _aml_fast(spec: MethodSpec):
    return ActiveMarkovLocalization(AML_FAST, spec.name)


def _aml_slow(spec: MethodSpec):
    return ActiveMarkovLocalization(AML_SLOW, spec.name)


def _optimal(spec: MethodSpec):
    return OptimalLocalization(OptimalConfig())


BUILDERS = {
    "anl": _anl, "markov": _markov, "aml-fast": _aml_fast, "aml-slow": _aml_slow, "aml": _aml, "optimal": _optimal,
}
# The one method whose parameters the command line sets; the presets fix theirs.
FREE_AML = "aml"
CHECKPOINT_METHOD = "anl"  # the one method that reads a checkpoint


def build_method(spec: MethodSpec):
    if spec.name not in BUILDERS:
        raise AnlError(f"unknown method '{spec.name}' (choose from {', '.join(BUILDERS)})")
    if spec.aml_parameters() and spec.name != FREE_AML:
        raise AnlError(f"--lookahead, --greedy, --max-states and --ties are for --method {FREE_AML}, not '{spec.name}'")
    if spec.checkpoint is not None and spec.name != CHECKPOINT_METHOD:
        raise AnlError(f"--checkpoint is for --method {CHECKPOINT_METHOD}, not '{spec.name}'")
    return BUILDERS[spec.name](spec)
