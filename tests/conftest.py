import os

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=1")  # ../conftest.py
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax

jax.config.update("jax_numpy_dtype_promotion", "strict")
jax.config.update("jax_default_matmul_precision", "highest")

import pytest  # noqa: E402


@pytest.fixture(autouse=True)
def _fresh_programs():
    """Each test compiles its own programs: none reused from another test of this process (a test
    that patches the physics must not meet a program compiled before the patch)."""
    from evoloco import runner

    runner.forget_programs()
    yield
