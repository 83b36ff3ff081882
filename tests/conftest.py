"""Shared fixtures: the Table II robot, a seeded random generator, and the browser check."""

from __future__ import annotations

import os
import signal
import threading

import numpy as np
import pytest

from qm_pin.model.params import TABLE_II
from qm_pin.model.robot import load_robot


#: Fixtures that need the real Pinocchio-CasADi generator (one C++ build of minutes and
#: 4.7 GB per cache, for the optional ``validate --engine pinocchio-casadi``).
GENERATOR_FIXTURES = frozenset({"real_generator", "paper_funcs", "borinot_funcs"})


def _needs_generator(item: pytest.Item) -> bool:
    return (item.get_closest_marker("generator") is not None
            or not GENERATOR_FIXTURES.isdisjoint(getattr(item, "fixturenames", ())))


#: Modules whose module-scoped fixtures are expensive (a set of whole commands run without a
#: compiler, a compiled MPC episode, a Dask cluster, Chromium, a wheel build, the site): with
#: ``-n`` one worker runs each module, so that each fixture is built once, not once per
#: worker.  Longest first (``pytest --durations``): the groups start before the single tests.
GROUPED_MODULES = ("test_no_compiler", "test_ocp_vehicles", "test_studies", "test_mpc",
                   "test_viewer_browser", "test_vehicle_viewer_browser", "test_packaging",
                   "test_docs")


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Every test that needs the generator carries the ``generator`` mark (deselected by
    default, pyproject.toml; ``pytest -m generator`` runs them) and the xdist group of that
    name, so that with ``-n`` one worker runs them one after another instead of a second
    worker waiting on the build's lock; the modules of GROUPED_MODULES form a group each.
    Grouped tests come first (the order of GROUPED_MODULES), the rest in file order."""
    rank = {name: i for i, name in enumerate(GROUPED_MODULES)}
    for item in items:
        if _needs_generator(item):
            item.add_marker(pytest.mark.generator)
            item.add_marker(pytest.mark.xdist_group("generator"))
        elif item.module.__name__.rpartition(".")[2] in rank:
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))
    items.sort(key=lambda item: rank.get(item.module.__name__.rpartition(".")[2],
                                         len(rank)))


@pytest.fixture(scope="session")
def robot():
    return load_robot(TABLE_II)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def chromium() -> None:
    """Skip without Debian's Chromium; fail instead when CI requires the browser tests
    (QM_PIN_REQUIRE_BROWSER=1, set by .ci/run)."""
    from qm_pin.viewer.browser import CHROMIUM, chromium_available

    if not chromium_available():
        if os.environ.get("QM_PIN_REQUIRE_BROWSER") == "1":
            pytest.fail(f"QM_PIN_REQUIRE_BROWSER=1 but there is no Chromium at {CHROMIUM}")
        pytest.skip(f"no Chromium at {CHROMIUM}")


@pytest.fixture(autouse=True)
def python_sigint():
    """Every test starts with Python's own SIGINT handler (KeyboardInterrupt), whatever the
    process inherited: a background job of a non-interactive shell starts with SIGINT
    ignored, and the outcome of a test must not depend on how pytest was started."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
