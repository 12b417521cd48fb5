"""``segctrl design`` text output: every margin the JSON has is printed."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("design", ["lqr", "pid_cascade"])
def test_design_text_shows_the_lower_and_the_upper_gain_margin(capsys, design):
    from segctrl.cli import main

    path = str(ROOT / "designs" / f"{design}.toml")
    assert main(["design", path, "--json"]) == 0
    m = json.loads(capsys.readouterr().out)["margins"]["per_input"]["F_T"]
    assert main(["design", path]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("margins at plant input F_T"))
    down = re.search(r"down ([-+][0-9.]+) dB", line)
    up = re.search(r"up ([-+][0-9.]+) dB", line)
    assert down and up, line
    assert float(down.group(1)) == pytest.approx(m["gain_margin_lower_db"], rel=1e-3)
    assert float(up.group(1)) == pytest.approx(m["gain_margin_upper_db"], rel=1e-3)
    assert m["gain_margin_upper_db"] > 20.0  # a real limit of the sampled loop, not infinity


def test_solve_time_budget_fraction_is_counted_from_the_times():
    from segctrl.controllers.mpc_common import solve_time_budget

    t = [0.001, 0.019, 0.0201, 0.05, 0.002]
    b = solve_time_budget(t, 0.02)
    assert b["steps_over_budget"] == pytest.approx(2 / 5)
    assert b["solve_time_max_ms"] == pytest.approx(50.0) and b["solve_time_budget_ms"] == pytest.approx(20.0)
    assert b["solve_time_median_ms"] == pytest.approx(19.0) and b["solve_steps"] == 5
    assert solve_time_budget([], 0.02)["steps_over_budget"] is None


class _FakeClock:
    """perf_counter whose k-th measured solve lasts 30 ms for every third step, 1 ms otherwise."""

    def __init__(self):
        self.now, self.calls = 0.0, 0

    def perf_counter(self):
        self.calls += 1
        if self.calls % 2 == 0:  # the end of a solve
            step = self.calls // 2 - 1
            self.now += 0.030 if step % 3 == 0 else 0.001
        return self.now

    def thread_time(self):
        return 0.0


@pytest.mark.parametrize("design", ["mpc_linear", "mpc_nonlinear"])
def test_mpc_design_json_has_the_real_time_keys_from_the_characterization_run(capsys, monkeypatch, design):
    import segctrl.controllers.mpc_common as mc
    from segctrl.cli import main

    clock = _FakeClock()
    monkeypatch.setattr(mc, "time", clock)
    assert main(["design", str(ROOT / "designs" / f"{design}.toml"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("solve_time_median_ms", "solve_time_p95_ms", "solve_time_max_ms", "steps_over_budget"):
        assert out[key] is not None, key
    n = out["solve_steps"]
    assert n == clock.calls // 2 and n > 10
    over = sum(1 for k in range(n) if k % 3 == 0)  # 30 ms > dt = 20 ms; 1 ms is within
    assert out["steps_over_budget"] == pytest.approx(over / n)
    assert out["solve_time_max_ms"] == pytest.approx(30.0, rel=1e-6)
    assert out["solve_time_budget_ms"] == pytest.approx(1e3 * out["dt"])
