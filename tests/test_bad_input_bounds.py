"""Bad input, second round: numbers beyond anything analysable, and numbers no sensor or estimator has.

Each CLI case runs ``segctrl`` in-process and asserts exit code 2, one stderr line naming the
option or field, the value and what is allowed, no traceback -- and, for the delays, that the
refusal comes within about a second (before the delayed loop is built).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from segctrl.cli import main
from segctrl.errors import ParameterError
from segctrl.limits import MAX_DELAY_STEPS, ResourceLimitError, check_delay


@pytest.fixture
def cli(capsys):
    """Run ``segctrl ARGV``; assert a one-line error (exit 2) holding every fragment; return it and the time."""

    def run(argv: list[str], *fragments: str) -> tuple[str, float]:
        t0 = time.perf_counter()
        rc = main([str(a) for a in argv])
        took = time.perf_counter() - t0
        err = capsys.readouterr().err
        assert "Traceback" not in err and "internal error" not in err, err
        assert "RuntimeWarning" not in err, err
        assert rc == 2, f"exit {rc}; stderr: {err}"
        lines = err.rstrip("\n").split("\n")
        assert len(lines) == 1 and lines[0].startswith("segctrl: error: "), err
        for frag in fragments:
            assert frag in lines[0], f"{frag!r} not in: {lines[0]}"
        return lines[0], took

    return run


def _design(tmp_path, body: str, name: str = "d.toml") -> str:
    path = tmp_path / name
    path.write_text(body)
    return str(path)


# ----------------------------------------------------------------------------- the analysed delay
@pytest.mark.parametrize("value", ["10.5", "1e6", "1e308", "inf", "nan"])
def test_design_delay_beyond_the_bound_is_refused_at_once(cli, value):
    _, took = cli(["design", "lqr", "--delay", value], "--delay", "[0, 10] s")
    assert took < 5.0  # was minutes (10.5 s) or a MemoryError (1e6)


def test_analysis_table_delay_beyond_the_bound(cli, tmp_path):
    path = _design(tmp_path, '[controller]\ntype = "lqr"\n[analysis]\ndelay = 1e308\n')
    cli(["design", path], "[analysis] delay", "1e+308", "[0, 10] s")


def test_delay_in_samples_of_a_fast_controller(cli, tmp_path):
    """10 s is allowed in seconds, but at dt = 1 ms it is 5,000 samples: the samples bound holds too."""
    path = _design(tmp_path, '[controller]\ntype = "lqr"\ndt = 0.001\n[analysis]\ndelay = 5.0\n')
    _, took = cli(["design", path], "[analysis] delay", "5,000 samples", f"{MAX_DELAY_STEPS:,} samples")
    assert took < 5.0
    _, took = cli(["design", path, "--delay", "2"], "--delay = 2.0", "2,000 samples", "1,000 samples")
    assert took < 5.0


def test_check_delay_is_the_measurement_delays_bound():
    from segctrl.constants import MAX_DELAY_STEPS as measurement_bound
    from segctrl.simulate.scenario import SCENARIO_CONSTRAINTS

    assert MAX_DELAY_STEPS == measurement_bound == SCENARIO_CONSTRAINTS["delay_steps"].high
    assert check_delay("delay", 0.0, 0.01) == 0
    assert check_delay("delay", 0.015, 0.01) == 2  # a fractional sample is one more stored input
    assert check_delay("delay", MAX_DELAY_STEPS * 0.01, 0.01) == MAX_DELAY_STEPS
    with pytest.raises(ResourceLimitError, match=r"delay = 10\.02: .*1,002 samples.*1,000 samples"):
        check_delay("delay", 10.02, 0.01)
    for bad in (math.inf, math.nan, -1.0):
        with pytest.raises(ParameterError, match="delay"):
            check_delay("delay", bad, 0.01)


def test_the_delayed_zoh_refuses_before_allocating():
    """The library entry where the delay becomes stored inputs refuses too (the report, the studio)."""
    from segctrl.analysis.loops import delayed_zoh

    A, B = np.zeros((4, 4)), np.ones((4, 2))
    with pytest.raises(ResourceLimitError, match=r"1e\+06 s at dt = 0\.01 s"):
        delayed_zoh(A, B, 0.01, 1e6)


# ----------------------------------------------------------------------------- estimators and sensors
@pytest.mark.parametrize(("table", "key", "value", "allowed"), [
    ("estimator", "force_noise", "1e308", "[0, 1000000] N"),
    ("estimator", "recovery", "1e308", "[0, 1000000] N"),
    ("estimator", "lean_noise", "100.0", "pi/2"),
    ("estimator", "bias_walk", "1e308", "(0, 1]"),
])
def test_kalman_settings_beyond_physical(cli, tmp_path, table, key, value, allowed):
    body = f'[controller]\ntype = "lqr"\n[estimator]\ntype = "kalman"\n{key} = {value}\n'
    cli(["design", _design(tmp_path, body)], key, allowed)


@pytest.mark.parametrize(("sensor", "key", "value", "allowed"), [
    ("gyro", "noise_density", "1e308", "[1e-12, 0.1]"),
    ("gyro", "noise_density", "1e-300", "[1e-12, 0.1]"),
    ("gyro", "full_scale", "1e308", "[0.1, 100] rad/s"),
    ("gyro", "bias_random_walk", "1e308", "[0, 1]"),
    ("gyro", "sample_rate", "1e308", "[1, 100000] Hz"),
    ("accelerometer", "noise_density", "1e308", "[1e-12, 1]"),
    ("accelerometer", "full_scale", "0.001", "[1, 10000]"),
    ("encoder", "counts_per_rev", "1e308", "[1, 100000000]"),
    ("faults", "encoder_dropout_length", "1e308", "[0, 3600] s"),
])
def test_sensor_fields_beyond_physical(cli, tmp_path, sensor, key, value, allowed):
    body = f'[controller]\ntype = "lqr"\n[estimator]\ntype = "kalman"\n[sensors.{sensor}]\n{key} = {value}\n'
    cli(["design", _design(tmp_path, body)], key, allowed)


# ----------------------------------------------------------------------------- state-space controllers
_ZEROS = "[0, 0, 0, 0, 0]"


@pytest.mark.parametrize(("matrices", "fragments"), [
    (f"Dc = [[1e308, 0, 0, 0, 0], {_ZEROS}]", ("Dc[0, 0] = 1e+308", "[-1e+08, 1e+08]")),
    (f"Dc = [[0, 0, nan, 0, 0], {_ZEROS}]", ("Dc[0, 2] = nan", "must be finite")),
    (f"Dc = [{_ZEROS}, [0, 0, 0, -inf, 0]]", ("Dc[1, 3] = -inf", "must be finite")),
    (f"Ac = [[0.5]]\nBc = [[0, 0, 0, 0, 0]]\nCc = [[0], [inf]]\nDc = [{_ZEROS}, {_ZEROS}]",
     ("Cc[1, 0] = inf", "must be finite")),
    (f"Ac = [[0.5, 2e8], [0, 0.5]]\nBc = [{_ZEROS}, {_ZEROS}]\nCc = [[0, 0], [0, 0]]\nDc = [{_ZEROS}, {_ZEROS}]",
     ("Ac[0, 1] = 200000000.0", "[-1e+08, 1e+08]")),
])
def test_statespace_matrices_finite_and_bounded(cli, tmp_path, matrices, fragments):
    body = f'[controller]\ntype = "statespace"\n{matrices}\n'
    cli(["design", _design(tmp_path, body)], "[controller]", *fragments)


def test_statespace_realization_that_overflows_is_refused():
    """Entries within the bound whose products with the plant still overflow: refused, no RuntimeWarning."""
    from segctrl.controllers.statespace import MATRIX_BOUND, StateSpaceController
    from segctrl.linearization import LinearModel

    n = 4
    plant = LinearModel(np.eye(n), np.full((n, 2), 1e300), state_names=("x", "x_dot", "theta", "theta_dot"),
                        input_names=("F_T", "beta"))
    with pytest.raises(ParameterError, match=r"overflows|non-finite"):
        StateSpaceController(plant, Dc=np.full((2, 5), MATRIX_BOUND), dt=0.01)


def test_statespace_controller_states_bounded():
    from segctrl.controllers.statespace import MAX_CONTROLLER_STATES, StateSpaceController

    n = MAX_CONTROLLER_STATES + 1
    with pytest.raises(ParameterError, match=rf"Ac has {n} states: at most {MAX_CONTROLLER_STATES}"):
        StateSpaceController(Ac=np.zeros((n, n)), Bc=np.zeros((n, 5)), Cc=np.zeros((2, n)), Dc=np.zeros((2, 5)))


# ----------------------------------------------------------------------------- found beyond the list
@pytest.mark.parametrize(("kind", "key", "value", "allowed"), [
    ("mpc_nonlinear", "horizon", "1000000000", "[1, 1000] samples"),
    ("mpc_nonlinear", "rk4_steps", "100000000", "[1, 1000]"),
    ("mpc_linear", "max_iter", "1e12", "[1, 1000000]"),
    ("pid_beta", "derivative_filter", "1e308", "(0, 3600] s"),  # was an internal error (singular matrix)
    ("pid_beta", "tracking_time", "1e308", "(0, 1000000000] s"),
    ("lqi", "tracking_time", "1e308", "(0, 1000000000] s"),
    ("pid_cascade", "inner_filter", "1e308", "(0, 3600] s"),
])
def test_controller_settings_that_hang_or_overflow(cli, tmp_path, kind, key, value, allowed):
    body = f'[controller]\ntype = "{kind}"\n{key} = {value}\n'
    cli(["design", _design(tmp_path, body)], key, allowed)


def test_simulate_top_speed_beyond_any_speed(cli):
    """``--speed-max 1e308`` printed a top speed of 309 digits; it is a speed like any other."""
    cli(["simulate", "lqr", "--speed-max", "1e308"], "speed_max", "(0, 50] m/s")


def test_recovery_push_max_beyond_any_push(cli):
    """``--push-max 1e308`` was refused only inside the grid, naming a grid step's force."""
    _, took = cli(["recovery", "lqr", "--kind", "push", "--push-max", "1e308"], "push", "1e+308", "10000")
    assert took < 5.0
    from segctrl.recovery import probe_grid

    with pytest.raises(ParameterError, match=r"push_max = 1e\+308 N: must be in \(0, 10000\] N"):
        probe_grid("push", None, None, push_max=1e308)


def _analysis_cases() -> list:
    from segctrl.analysis.settings import DELAY_RANGE, FLOOR_CONSTRAINTS
    from segctrl.validation import invalid_examples

    return [pytest.param(key, bad, id=f"{key}-{what}")
            for key, rng in {"delay": DELAY_RANGE, **FLOOR_CONSTRAINTS}.items()
            for what, bad in invalid_examples(rng) if not isinstance(bad, str)]


@pytest.mark.parametrize(("key", "bad"), _analysis_cases())
def test_every_analysis_key_refuses_its_generated_invalid_values(tmp_path, key, bad):
    """The [analysis] table's declared ranges, by the contract battery's generated values."""
    from segctrl.design import load_design
    from segctrl.errors import SegctrlError

    text = "nan" if math.isnan(bad) else ("inf" if bad == math.inf else repr(bad))
    path = _design(tmp_path, f'[controller]\ntype = "lqr"\n[analysis]\n{key} = {text}\n')
    with pytest.raises(SegctrlError, match=rf"\[analysis\] {key}"):
        load_design(path)


@pytest.mark.parametrize(("body", "fragment"), [
    ('type = "lqr"\nQ = [1e308, 1, 1, 1]\nR = [1]', "Q[0, 0] = 1e+308: must be in [-1e+100, 1e+100]"),  # overflowed
    ('type = "lqr"\nQ = [1, 1, 1, 1]\nR = [nan]', "R[0, 0] = nan: must be finite"),
    ('type = "mpc_linear"\nQ = [1, 1, 1e308, 1]', "Q[2, 2] = 1e+308: must be in [-1e+100, 1e+100]"),
])
def test_weights_finite_and_bounded(cli, tmp_path, body, fragment):
    """LQ and MPC weights: ``Q = 1e308`` printed numpy's overflow RuntimeWarning; the entry is named."""
    cli(["design", _design(tmp_path, f"[controller]\n{body}\n")], "[controller]", fragment)


def test_a_long_delay_analysis_is_announced_before_it_runs(capsys, monkeypatch):
    """Inside the bound an analysed delay still costs time with the cube of its samples: ``segctrl design``
    says how long before the work (here with the threshold lowered, on a short delay)."""
    import segctrl.design_analysis as da
    from segctrl.limits import delay_analysis_seconds

    assert delay_analysis_seconds(100) == pytest.approx(30.0) and delay_analysis_seconds(200) == pytest.approx(240.0)
    assert delay_analysis_seconds(0) == 0.0
    assert main(["design", "lqr", "--delay", "0.05", "--json"]) == 0
    assert "segctrl: analysing" not in capsys.readouterr().err  # 5 samples: well under the threshold
    monkeypatch.setattr(da, "ANNOUNCE_DELAY_ANALYSIS_S", 0.0)
    assert main(["design", "lqr", "--delay", "0.05", "--json"]) == 0
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("segctrl: analysing")]
    assert lines == ["segctrl: analysing the loop with 5 samples of delay (0.05 s at dt = 0.01 s): about "
                     f"{da.fmt_seconds(delay_analysis_seconds(5))} of compute (the margins' cost grows with the cube "
                     "of the delay's samples)"]
    monkeypatch.setattr(da, "ANNOUNCE_DELAY_ANALYSIS_S", 0.0)
    assert main(["design", "lqr", "--json"]) == 0
    assert "segctrl: analysing" not in capsys.readouterr().err  # no delay: nothing to announce
