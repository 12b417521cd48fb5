"""The exported MATLAB script run in GNU Octave (with its control package), where installed.

MATLAB is not installed here; Octave runs the same ``.m``: it rebuilds the plant and the
controller as ``ss`` objects from the ``.mat``, closes the loop with ``feedback`` and prints the
closed-loop poles, which must be segctrl's (measured 2e-15 to 9e-14 on the shipped linear
designs with Octave 7.3 and control 3.4). Skipped where ``octave`` or its control package is
missing (``apt-get install octave octave-control``).
"""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest

from segctrl.design import load_design
from segctrl.export.matlab import export_matlab

pytestmark = pytest.mark.skipif(shutil.which("octave") is None, reason="GNU Octave is not installed")

_EVAL = ("pkg load control; set(0, 'defaultfigurevisible', 'off'); run('{script}'); "
         "q = sort(p); r = sort(S.closed_loop_poles(:)); "
         "printf('RESULT n=%d maxdiff=%.17g\\n', numel(q), max(abs(q - r)));")


@pytest.fixture(scope="module")
def octave_control():
    r = subprocess.run(["octave", "--no-gui", "--quiet", "--eval", "pkg load control"], capture_output=True,
                       text=True, timeout=120)
    if r.returncode != 0:
        pytest.skip(f"Octave's control package does not load: {r.stderr.strip()[:200]}")


@pytest.mark.parametrize("name", ["lqr", "pid_cascade", "lqg"])
def test_the_exported_script_gives_segctrls_closed_loop_poles_in_octave(name, tmp_path, octave_control):
    out = export_matlab(load_design(name), tmp_path)
    script = next(tmp_path.glob("*_closed_loop.m")).name
    r = subprocess.run(["octave", "--no-gui", "--quiet", "--eval", _EVAL.format(script=script)], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)
    hit = re.search(r"RESULT n=(\d+) maxdiff=(\S+)", r.stdout)
    assert hit, (r.stdout[-2000:], r.stderr[-2000:], out)
    assert int(hit.group(1)) >= 4
    assert float(hit.group(2)) < 1e-10
