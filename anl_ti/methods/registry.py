"""Localization methods by name, as `anl eval --method NAME` picks them."""
from dataclasses import dataclass, replace

from anl_ti.envs.registry import env_spec, first_person_envs
from anl_ti.errors import AnlError
from anl_ti.methods.aml import AML_FAST, AML_SLOW, ActiveMarkovLocalization
from anl_ti.methods.aml3d import AML_SLOW_3D, ActiveMarkovLocalization3D
from anl_ti.methods.explore import ExploreThenTurn
from anl_ti.methods.anl import PolicyAgent
from anl_ti.methods.markov import MarkovLocalization
from anl_ti.methods.optimal_batch import OptimalConfig, OptimalLocalization
from anl_ti.models.checkpoint import load_policy


# The one method whose parameters the command line sets; the presets fix theirs.
FREE_AML = "aml"
AML_PRESETS = {"aml-fast": AML_FAST, "aml-slow": AML_SLOW, FREE_AML: AML_FAST}
AML_PRESETS_3D = {"aml-fast": AML_FAST, "aml-slow": AML_SLOW_3D, FREE_AML: AML_FAST}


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
    env_options: tuple = ()  # (name, value) pairs of the env kind's options (anl_ti.envs.registry)

    def env_spec(self):
        return env_spec(self.env, **dict(self.env_options))

    def aml_parameters(self) -> dict:
        given = {"lookahead": self.lookahead, "greedy": self.greedy, "max_states": self.max_states, "ties": self.ties}
        return {key: value for key, value in given.items() if value is not None}


def _markov(spec: MethodSpec):
    return MarkovLocalization()


def _anl(spec: MethodSpec):
    env = spec.env_spec()
    path = spec.checkpoint or env.shipped_policy(spec.size, spec.episode_length)
    if spec.checkpoint is None and not path.exists():
        raise AnlError(f"{env.missing_policy(spec.size, spec.episode_length)}; pass --checkpoint FILE")
    policy, _ = load_policy(path, env, spec.size, spec.episode_length)
    return PolicyAgent(policy)


def _aml(spec: MethodSpec):
    """AML on the env kind's own tables (Maze2D) or on a perceptual model's state features (3D)."""
    env = spec.env_spec()
    presets = AML_PRESETS if env.make_state_features is None else AML_PRESETS_3D
    config = replace(presets[FREE_AML], **spec.aml_parameters()) if spec.name == FREE_AML else presets[spec.name]
    if env.make_state_features is None:
        return ActiveMarkovLocalization(config, spec.name)
    source = env.make_state_features()
    return ActiveMarkovLocalization3D(config, source.build, spec.name, source.setting)


def _explore(spec: MethodSpec):
    return ExploreThenTurn()


def _optimal(spec: MethodSpec):
    return OptimalLocalization(OptimalConfig())


BUILDERS = {"anl": _anl, "markov": _markov, "aml-fast": _aml, "aml-slow": _aml, "aml": _aml, "optimal": _optimal,
            "explore": _explore}
CHECKPOINT_METHOD = "anl"  # the one method that reads a checkpoint
# The env kinds of the methods that do not run in every one (() -> their names): optimal searches Maze2D's exact
# hypotheses (its tables hold designs up to 63 cells a side), explore scripts its moves for a first-person belief.
METHOD_ENVS = {"optimal": lambda: ("maze2d",), "explore": first_person_envs}


def check_method(name: str, env: str) -> None:
    """Refuse, before any work, a method that does not exist or does not run in `env`."""
    if name not in BUILDERS:
        raise AnlError(f"unknown method '{name}' (choose from {', '.join(BUILDERS)})")
    envs = METHOD_ENVS[name]() if name in METHOD_ENVS else (env,)
    if env not in envs:
        raise AnlError(f"--method {name} is for {' and '.join(envs)} only, not {env}")


def build_method(spec: MethodSpec):
    check_method(spec.name, spec.env)
    if spec.aml_parameters() and spec.name != FREE_AML:
        raise AnlError(f"--lookahead, --greedy, --max-states and --ties are for --method {FREE_AML}, not '{spec.name}'")
    if spec.checkpoint is not None and spec.name != CHECKPOINT_METHOD:
        raise AnlError(f"--checkpoint is for --method {CHECKPOINT_METHOD}, not '{spec.name}'")
    return BUILDERS[spec.name](spec)
