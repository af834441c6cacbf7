"""Environment kinds by name, as the CLI's `env` argument picks them.

Each kind's `anl_ti.envs.specs.EnvSpec` lives in its own module (`Options` and `spec`
there), imported on first use so that the command line starts quickly; adding
a kind is one entry here and the module it names. What differs between kinds (defaults,
first person or not, shipped policies, the eval line, the table, the Gymnasium factory)
is on the spec; the few questions asked across kinds (which take a flag) are answered here.
"""
import importlib
from dataclasses import dataclass

from anl_ti.errors import AnlError

SPEC_MODULES = {"maze2d": "anl_ti.envs.maze2d_spec", "maze3d": "anl_ti.envs.maze3d_spec",
                "office": "anl_ti.envs.office_spec"}
ENV_NAMES = tuple(SPEC_MODULES)
# What `anl eval` means with no env argument: the mission's headline, `anl eval --unseen-textures`.
DEFAULT_EVAL_ENV = "maze3d"


@dataclass(frozen=True)
class Transfer:
    """`anl transfer NAME`: a policy of `source` (by default the shipped one of `source_options`) run on `target`."""

    source: str
    target: str
    source_options: tuple = ()


TRANSFERS = {"maze3d-to-office": Transfer("maze3d", "office", (("landmarks", 10),))}


def env_spec(name: str, **options):
    """The `EnvSpec` registered as `name`, for its options (Maze2D: arch; Maze3D: landmarks, textures,
    perception; the office: lights, perception): each kind's module has `Options` and `spec(options)`."""
    if name not in SPEC_MODULES:
        raise AnlError(f"unknown environment '{name}' (choose from {', '.join(ENV_NAMES)})")
    module = importlib.import_module(SPEC_MODULES[name])
    try:
        return module.spec(module.Options(**options))
    except TypeError as exc:
        raise AnlError(f"{name}: {exc}") from None


def kinds_where(holds) -> tuple[str, ...]:
    """The names of the kinds whose (default) spec satisfies `holds(spec)`, in registry order."""
    return tuple(name for name in ENV_NAMES if holds(env_spec(name)))


def first_person_envs() -> tuple[str, ...]:
    """The kinds seen in first person through a perceptual model (their specs' `first_person`)."""
    return kinds_where(lambda spec: spec.first_person)


def flag_text(flag: str) -> str:
    """A keyword's command-line form: unseen_textures -> --unseen-textures."""
    return "--" + flag.replace("_", "-")


def refuse_flags(name: str, given: dict, field: str) -> None:
    """One line naming the flags given (a value, not None nor False) that kind `name` does not take, grouped by
    the kinds that do: `field` is the spec's list of them (eval_flags, train_flags)."""
    taken = getattr(env_spec(name), field)
    refused = [flag for flag, value in given.items() if value is not None and value is not False and flag not in taken]
    groups: dict[tuple[str, ...], list[str]] = {}
    for flag in refused:
        groups.setdefault(kinds_where(lambda spec: flag in getattr(spec, field)), []).append(flag)
    for kinds, flags in groups.items():
        raise AnlError(f"{', '.join(map(flag_text, flags))}: for {' and '.join(kinds)} only, not {name}")
