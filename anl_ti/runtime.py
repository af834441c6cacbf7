"""Taichi initialisation: once per process, never at import time."""
import contextlib
import io
import os

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")

import taichi as ti  # noqa: E402

_initialised = False


def init_taichi(num_threads: int | None = None, debug: bool = False) -> None:
    """Start the Taichi CPU runtime in this process (idempotent).

    `num_threads` defaults to every core; A3C workers pass 1 so that two workers
    do not fight over two cores.
    """
    global _initialised
    if _initialised:
        return
    kwargs = {"arch": ti.cpu, "default_fp": ti.f32, "debug": debug, "log_level": ti.WARN}
    if num_threads is not None:
        kwargs["cpu_max_num_threads"] = num_threads
    # ti.init prints "Starting on arch=..." to stdout, where results go.
    with contextlib.redirect_stdout(io.StringIO()):
        ti.init(**kwargs)
    _initialised = True
