#!/usr/bin/env bash
# Set up (editable install with the test extra; numba is a core dependency) and run the whole test suite.
# The suite runs on two pytest-xdist worker processes (CI's two cores), each taking whole test files
# (--dist loadfile: a file's module fixtures are built once), in the order tests/conftest.py gives:
# the longest files first, so that neither worker is left with a long file at the end.
# SEGCTRL_TEST_WORKERS=0 runs it in this one process; options after the script's name go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install --quiet --disable-pip-version-check -e ".[test,studio]"
# One BLAS thread per test process (unless the caller sets it): two workers, each with a BLAS pool of
# its own, would put four threads on two cores, and OpenBLAS's waiting threads then slow the many small
# products of the analysis tests down by half (measured: 13 s of CPU on two threads, 7.5 s on one).
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}" MKL_NUM_THREADS="${MKL_NUM_THREADS:-1}"
# --durations: the 25 slowest tests at the end of the log, for whoever trims the suite's time next
python -m pytest -n "${SEGCTRL_TEST_WORKERS:-2}" --dist loadfile --no-loadscope-reorder --durations=25 "$@"
