"""Table 2 of the report, reproduced row by row from the physics.

The tolerances are the README's claim ("every row agrees within 0.4 % in tip distance and
0.006 s in tip time, with the same tip direction"), written here, not read from the code under
test; so is the report's table (thrust N, tip x m, tip time s, tip theta rad; beta = 0.1 rad).
"""

import pytest

from segctrl.reproduce import TABLE2, TABLE2_BETA
from segctrl.simulate import simulate_open_loop

#: The README's agreement: relative tip distance and absolute tip time (s).
README_X_REL = 0.004
README_TIME_S = 0.006

#: Table 2 of the report (section 3.4), beta = 0.1 rad from rest.
REPORT_BETA = 0.1
REPORT_TABLE2 = (
    (50.0, -0.4847, 1.24, 1.57),
    (80.0, 0.4642, 1.75, 1.57),
    (90.0, 2.7151, 1.87, -1.57),
    (100.0, 2.2203, 1.51, -1.57),
    (88.0, 3.0763, 2.07, -1.57),
    (86.0, 3.5093, 3.01, 1.57),
    (86.09, 6.6726, 3.42, -1.57),
    (86.081, 7.4120, 3.64, -1.57),
    (86.073, 13.4261, 5.05, -1.57),
    (86.074, 9.6520, 4.22, -1.57),
    (86.07375, 9.9732, 4.29, -1.57),
    (86.07374, 9.9841, 4.30, -1.57),
    (86.07373, 10.0022, 4.30, -1.57),
)


def test_the_code_reproduces_the_reports_table():
    assert TABLE2 == REPORT_TABLE2 and TABLE2_BETA == REPORT_BETA


@pytest.mark.parametrize("row", REPORT_TABLE2, ids=[f"table2[{r[0]:g}]" for r in REPORT_TABLE2])
def test_table2_row(row):
    thrust, x_report, t_report, theta_report = row
    res = simulate_open_loop(thrust=thrust, beta=REPORT_BETA, model="linear")
    assert res.tipped
    assert abs(res.tip.x - x_report) / abs(x_report) <= README_X_REL
    assert abs(res.tip.time - t_report) <= README_TIME_S
    assert (res.tip.theta > 0) == (theta_report > 0)


def test_integrator_is_not_the_limit():
    """Halving the tolerances moves the most ill-conditioned row far less than its tolerance."""
    a = simulate_open_loop(thrust=86.07373, beta=0.1, model="linear", rtol=1e-11, atol=1e-12)
    b = simulate_open_loop(thrust=86.07373, beta=0.1, model="linear", rtol=1e-13, atol=1e-14)
    assert abs(a.tip.x - b.tip.x) / abs(b.tip.x) < 1e-5
