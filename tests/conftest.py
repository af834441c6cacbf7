import pytest
import torch

from anl_ti.runtime import init_taichi


@pytest.fixture(scope="session", autouse=True)
def taichi_runtime():
    """One Taichi CPU runtime for the whole test session, and one torch thread
    (CI has 2 cores; more threads only spin against Taichi's)."""
    torch.set_num_threads(1)
    init_taichi()
