"""Shared fixtures: the default transporter, and figure cleanup; the order the files run in."""

from __future__ import annotations

import pytest
from hypothesis import settings

from segctrl.params import TransporterParams

# Property tests draw the same examples on every run and machine (the suite is deterministic): a
# law that fails shows on every run, not on one in a hundred.
settings.register_profile("segctrl", derandomize=True)
settings.load_profile("segctrl")

#: The longest test files (CPU seconds each under coverage, 2026-12-15), longest first. scripts/test.sh
#: runs the suite on two workers that take whole files in collection order: these start first, so the
#: many short files fill in at the end and neither worker is left alone with a long one. The wheel and
#: README tests are first because most of their time is in subprocesses (wall time, not this CPU).
LONGEST_FIRST: tuple[str, ...] = (
    "test_wheel.py",                # ~50 s: builds and installs the wheel, a report compiles its kernels there
    "test_readme_examples.py",      # ~25 s in a fresh interpreter
    "test_sil.py",                  # ~60 s
    "test_report_background.py",    # ~50 s
    "test_report_objects.py",       # ~45 s
    "test_mpc_nonlinear_batch.py",  # ~40 s
    "test_controllers_contract.py",
    "test_analysis_delay.py",
    "test_mpc_batch.py",
    "test_plotting.py",
    "test_studio_model.py",
    "test_bad_input.py",
    "test_engine_closedloop.py",
    "test_verdict.py",
)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The files of :data:`LONGEST_FIRST` first, in that order; every other file after them, in its
    own order (the sort is stable, and a file's tests keep theirs)."""
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


@pytest.fixture
def params() -> TransporterParams:
    """The report's transporter (Figure 12)."""
    return TransporterParams()


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    import sys

    if "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].close("all")
