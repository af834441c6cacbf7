"""Environment kinds by name, as the CLI's `env` argument picks them.

Each kind's `anl_ti.envs.specs.EnvSpec` lives in its own module (named SPEC
there), imported on first use so that the command line starts quickly; adding
a kind is one entry here and the module it names.
"""
import importlib

from anl_ti.errors import AnlError

SPEC_MODULES = {"maze2d": "anl_ti.envs.maze2d_spec"}
ENV_NAMES = tuple(SPEC_MODULES)


def env_spec(name: str):
    """The `EnvSpec` registered as `name`."""
    if name not in SPEC_MODULES:
        raise AnlError(f"unknown environment '{name}' (choose from {', '.join(ENV_NAMES)})")
    return importlib.import_module(SPEC_MODULES[name]).SPEC
