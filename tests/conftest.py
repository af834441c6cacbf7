import pytest

from anl_ti.runtime import init_taichi


@pytest.fixture(scope="session", autouse=True)
def taichi_runtime():
    """One Taichi CPU runtime for the whole test session."""
    init_taichi()
