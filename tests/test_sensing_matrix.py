"""Every shipped feedback design runs on sensors with every estimator.

Each design of ``designs/`` whose controller feeds back the state (every type but the open loop)
is simulated through the CLI, in-process, with ``--estimator`` set to each of the estimators: a
short recovery from a 0.05 rad tilt. The run must finish, report the estimator it ran on, its
estimation errors and the verdict, and stay upright. A combination the library refuses would
have to be one clear line on stderr with exit 2; none is refused today, so any refusal fails.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

from segctrl.cli import main
from segctrl.estimation import ESTIMATOR_TYPES

DESIGNS = Path(__file__).resolve().parents[1] / "designs"


#: Shipped designs left out of the matrix: the nonlinear MPC's twin on F_T alone (the same class and
#: estimator path as mpc_nonlinear; its casadi build would cost the suite five more seconds per estimator).
TWINS = {"mpc_nonlinear_thrust"}


def _feedback_designs() -> list[Path]:
    out = []
    for path in sorted(DESIGNS.glob("*.toml")):
        table = tomllib.loads(path.read_text()).get("controller")
        if table is not None and table.get("type") != "open_loop" and path.stem not in TWINS:
            out.append(path)
    return out


FEEDBACK = _feedback_designs()


def test_the_matrix_covers_the_shipped_feedback_designs():
    names = {p.stem for p in FEEDBACK}
    assert {"lqr", "lqg", "complementary", "lqi_speed", "mpc_linear", "mpc_nonlinear", "pid_beta",
            "pid_cascade", "pole_placement"} <= names
    assert "open_loop" not in names and "default" not in names


@pytest.mark.parametrize("estimator", ESTIMATOR_TYPES)
@pytest.mark.parametrize("design", FEEDBACK, ids=lambda p: p.stem)
def test_every_feedback_design_runs_with_every_estimator(capsys, design, estimator):
    code = main(["simulate", str(design), "--estimator", estimator, "--t-end", "1", "--theta0", "0.05", "--json"])
    cap = capsys.readouterr()
    assert code == 0, cap.err  # a refusal would be exit 2 with one line; none is expected
    d = json.loads(cap.out)
    assert d["estimator"] == estimator
    assert d["t_end"] == 1.0 and d["time_upright"] == pytest.approx(1.0)
    for key in ("upright", "runaway", "ok"):  # the verdict is computed
        assert isinstance(d[key], bool), key
    assert d["upright"] and not d["tipped"]
    assert 0.0 <= d["estimation_rms_theta"] <= d["estimation_max_theta"] < 0.1  # rad
    if estimator != "none":
        assert d["estimation_rms_theta"] > 0.0  # an estimate, not the state handed through
