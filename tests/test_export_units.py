"""``segctrl export --output-units``: the C library's first output in thrust, wheel torque or motor current."""

from __future__ import annotations

import numpy as np
import pytest

from segctrl.controllers.registry import controller_from_design
from segctrl.design import load_design, parse_design
from segctrl.errors import ParameterError
from segctrl.export.units import check_output_units, output_units, scaled_form, scaled_limits
from tests.cli_support import run_main

DRIVE = ('name = "hb"\n[controller]\ntype = "lqi"\ninputs = "F_T"\nmax_state = [1.0, 0.1, 0.5, 1.0]\n'
         'max_input = [100.0]\n[plant]\ntype = "slip"\ntorque_constant = 0.8\nphase_current_max = 50.0\n')


def _files(folder) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_thrust_is_the_export_as_it_was(capsys, tmp_path):
    """The default and ``--output-units thrust`` write the golden export byte for byte."""
    from segctrl.export.c_export import c_files
    from segctrl.export.common import exportable_controller

    a, b = tmp_path / "a", tmp_path / "b"
    assert run_main(capsys, "export", "lqi_speed", "--target", "c", "--out", str(a)).returncode == 0
    r = run_main(capsys, "export", "lqi_speed", "--target", "c", "--out", str(b), "--output-units", "thrust")
    assert r.returncode == 0 and _files(a) == _files(b)
    golden = c_files(exportable_controller(load_design("lqi_speed"), "c"), "lqi_speed",
                     description="design 'lqi_speed', controller lqi")
    assert {k: v.encode() for k, v in golden.items()} == _files(a)


def test_the_conversions_and_their_statement():
    d = parse_design(DRIVE)
    R = d.params.wheel_radius
    torque, w1 = output_units("wheel_torque", d)
    current, w2 = output_units("motor_current", d)
    assert (torque.scale, torque.field, torque.unit) == (pytest.approx(R), "wheel_torque", "N m")
    assert (current.scale, current.field, current.unit) == (pytest.approx(R / 0.8), "motor_current", "A")
    assert "k_t = 0.8 N m/A" in current.conversion and not w1 and not w2
    _, warned = output_units("motor_current", load_design("lqi_speed"))  # no torque constant: the default, said
    assert len(warned) == 1 and "k_t = 1.2 N m/A" in warned[0]
    with pytest.raises(ParameterError, match="--output-units"):
        check_output_units("volts")


def test_the_scaled_form_computes_scale_times_the_thrust():
    d = parse_design(DRIVE)
    ctrl = controller_from_design(d)
    form, s = ctrl.linear_form(), 0.127 / 0.8
    sf = scaled_form(form, s)
    rng = np.random.default_rng(2)
    z, w = rng.standard_normal((7, form.n_states)), rng.standard_normal((7, 5))
    u, us = form.output(z, w), sf.output(z, w)
    np.testing.assert_allclose(us[:, 0], s * u[:, 0], rtol=1e-12)
    np.testing.assert_array_equal(us[:, 1], u[:, 1])
    sat = np.clip(u, -50, 50)
    np.testing.assert_allclose(sf.update(z, w, us, sat * np.array([s, 1.0])), form.update(z, w, u, sat), rtol=1e-12)
    lim = scaled_limits(ctrl.limits_, s)
    assert lim.thrust_max == pytest.approx(s * ctrl.limits_.thrust_max) and lim.beta_max == ctrl.limits_.beta_max
    # the drive's current limit set the thrust limit: in current, the export's limit is phase_current_max
    assert lim.thrust_max == pytest.approx(50.0)


def test_cli_writes_the_member_and_the_conversion(capsys, tmp_path):
    design = tmp_path / "hb.toml"
    design.write_text(DRIVE, encoding="utf-8")
    r = run_main(capsys, "export", str(design), "--target", "c", "--out", str(tmp_path / "c"), "--output-units",
                 "motor_current", "--json")
    assert r.returncode == 0, r.stderr
    header = (tmp_path / "c" / "hb.h").read_text()
    assert "hb_real motor_current;" in header and "HB_CURRENT_MAX 50" in header
    assert "F_T R / k_t, R = 0.127 m, k_t = 0.8 N m/A" in header
    source = (tmp_path / "c" / "hb.c").read_text()
    assert "out->motor_current = u_sat[0];" in source and "F_T" not in source.split("void hb_step")[1]
    readme = (tmp_path / "c" / "README.md").read_text()
    assert "set_motor_current(out.motor_current)" in readme and "|motor_current| <= 50 A" in readme


def test_compiled_output_is_scale_times_the_thrust(tmp_path):
    """The C library compiled (where a compiler is found): the same sample gives R times the thrust in N m."""
    from segctrl.export import c_linear
    from segctrl.export.build import CompiledController, CompilerError

    d = load_design("lqi_speed")
    ctrl = controller_from_design(d)
    form, R = ctrl.linear_form(), d.params.wheel_radius
    torque, _ = output_units("wheel_torque", d)
    try:
        plain = CompiledController(c_linear.generate_c(form, ctrl.limits_, "plain"), "plain")
        scaled = CompiledController(c_linear.generate_c(scaled_form(form, R), scaled_limits(ctrl.limits_, R),
                                                        "scaled", output=torque), "scaled")
    except CompilerError as exc:
        pytest.skip(str(exc))
    try:
        for w in ([0, 0, 0.05, 0.1, 0], [0.2, 0.5, -0.02, 0.3, 1.0], [0, 0, 0.5, 0, 0]):  # the last saturates
            f, beta = plain.step(np.asarray(w, dtype=float))
            tau, beta2 = scaled.step(np.asarray(w, dtype=float))
            assert tau == pytest.approx(R * f, rel=1e-12) and beta2 == beta
    finally:
        plain.cleanup()
        scaled.cleanup()


def test_other_targets_and_controllers(capsys, tmp_path):
    r = run_main(capsys, "export", "lqr", "--target", "matlab", "--out", str(tmp_path / "m"), "--output-units",
                 "wheel_torque")
    assert r.returncode == 0 and "warning: --output-units wheel_torque applies to --target c only" in r.stderr
    bad = run_main(capsys, "export", "lqr", "--target", "c", "--out", str(tmp_path / "x"), "--output-units", "volts")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "--output-units" in bad.stderr
