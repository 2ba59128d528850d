"""Shared test helpers: where the real dataset samples live (../shared/data), and a marker for tests that need them.

The suite runs in one process per core (pytest-xdist, pyproject's addopts), so each process and every notebook kernel
or benchmark it starts computes on one thread: more threads than cores make torch's threads wait on each other,
many times slower."""
import os
from pathlib import Path

os.environ["OMP_NUM_THREADS"] = "1"     # before torch is imported: this process and its children

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)

SHARED_DATA = Path(os.environ.get("OSN_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
needs_shared = pytest.mark.skipif(not SHARED_DATA.is_dir(), reason="../shared/data is absent")


@pytest.fixture
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is absent")
    return SHARED_DATA


# The modules whose tests run whole programs (online learning, notebooks, benchmarks, the CLI), before the unit
# tests: pytest-xdist hands out tests in this order, so the quick ones fill the processes' last minutes instead of
# one process finishing a long test alone.
FIRST = ("test_online", "test_notebooks", "test_benchmark", "test_report", "test_cli")


def pytest_collection_modifyitems(items):
    """The modules of FIRST first (a stable sort: the order within each part stays). A module's tests that use one of
    its module-scoped fixtures (a notebook's run, the report's, the CLI's) go to one process (xdist_group, for
    --dist loadgroup), so that the fixture is made once; the other tests go wherever a process is free."""
    items.sort(key=lambda item: item.module.__name__ not in FIRST)
    for item in items:
        if any(defs[-1].scope == "module" for defs in item._fixtureinfo.name2fixturedefs.values()):
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))
