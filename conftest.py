"""Suite-wide collection rules (tests/ and notebooks/): the notebooks belong to the slow tier, and
tests marked multihost are deselected unless the -m expression names them
(`pytest -m multihost tests/test_sharding.py`)."""

import pytest


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.path.suffix == ".ipynb":
            item.add_marker(pytest.mark.slow)
    if "multihost" in (config.option.markexpr or ""):
        return
    kept = [item for item in items if item.get_closest_marker("multihost") is None]
    if len(kept) < len(items):
        config.hook.pytest_deselected(items=[i for i in items if i not in kept])
        items[:] = kept
