"""Environment kinds by name, as the CLI's `env` argument picks them.

Each kind's `anl_ti.envs.specs.EnvSpec` lives in its own module (`Options` and `spec`
there), imported on first use so that the command line starts quickly; adding
a kind is one entry here and the module it names.
"""
import importlib

from anl_ti.errors import AnlError

SPEC_MODULES = {"maze2d": "anl_ti.envs.maze2d_spec", "maze3d": "anl_ti.envs.maze3d_spec",
                "office": "anl_ti.envs.office_spec"}
ENV_NAMES = tuple(SPEC_MODULES)
# The kinds seen in first person through a perceptual model (their specs' `first_person`), and the
# Maze3D landmark count a command takes when none is given.
FIRST_PERSON_ENVS = ("maze3d", "office")
MAZE3D_DEFAULT_LANDMARKS = 5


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
