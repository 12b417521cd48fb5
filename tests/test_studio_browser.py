"""The studio in a real browser: headless Chromium loads the page from ``segctrl studio`` on a
free port, a weight typed into its control moves the pole map and the margins shown to the
values ``segctrl design`` gives for that setting, Save writes that design, a bad value shows
the command line's message next to the control; switched to a Kalman filter, the page shows
the margins ``segctrl design --json`` gives under "output_feedback", and the saved file holds
the [estimator] and [sensors] tables that reproduce them. Skips, with the reason, without Chromium, its
driver, selenium or Bokeh (as tests/test_report_browser.py)."""

from __future__ import annotations

import json
import shutil
import tomllib

import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
DRIVER = shutil.which("chromedriver")
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-dev-shm-usage", "--window-size=1500,1200")


def _why_skip() -> str | None:
    if CHROMIUM is None:
        return "chromium not installed (apt-get install chromium chromium-driver)"
    if DRIVER is None:
        return "chromedriver not installed (apt-get install chromium-driver)"
    for module, extra in (("selenium", "test"), ("bokeh", "studio")):
        try:
            __import__(module)
        except ImportError:
            return f"{module} not installed (pip install 'segctrl[{extra}]')"
    return None


pytestmark = pytest.mark.skipif(_why_skip() is not None, reason=_why_skip() or "")

#: Finds an element by CSS selector through every shadow root (Bokeh draws each widget in one).
DEEP = """
function deep(root, sel) {
  const hit = root.querySelector(sel);
  if (hit) return hit;
  for (const el of root.querySelectorAll('*')) {
    if (el.shadowRoot) { const h = deep(el.shadowRoot, sel); if (h) return h; }
  }
  return null;
}
"""


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in FLAGS:
        opts.add_argument(flag)
    opts.add_argument(f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}")
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    try:
        driver = webdriver.Chrome(service=Service(executable_path=DRIVER), options=opts)
    except Exception as exc:  # a broken install is a skip with the reason, not an error
        pytest.skip(f"headless Chromium did not start: {type(exc).__name__}: {str(exc).splitlines()[0]}")
    driver.set_page_load_timeout(60)
    yield driver
    driver.quit()


@pytest.fixture(scope="module")
def studio(tmp_path_factory):
    from studio_support import StudioProcess

    folder = tmp_path_factory.mktemp("studio-start")
    proc = StudioProcess("lqr", cwd=folder)
    proc.folder = folder
    yield proc
    assert proc.interrupt() == 0, "".join(proc.stderr)


def _text(browser, cls: str) -> str | None:
    """The text a Div shows (its shadow root's content without the style sheets)."""
    return browser.execute_script(DEEP + f"""
        const h = deep(document, '.{cls}');
        if (!h) return null;
        return Array.from(h.shadowRoot.children).filter(e => e.tagName !== 'STYLE')
                    .map(e => e.textContent).join('');""")


def _type(browser, cls: str, text: str) -> None:
    """Type into a TextInput as a user does: delete its text, type, Enter."""
    from selenium.webdriver.common.keys import Keys

    box = browser.execute_script(DEEP + f"return deep(document, '.{cls}').shadowRoot.querySelector('input');")
    old = box.get_attribute("value") or ""
    box.send_keys(Keys.END + Keys.BACKSPACE * len(old) + text + Keys.ENTER)


def _poles(browser, source: str = "poles_source") -> list[list[float]]:
    return browser.execute_script(f"""
        const d = Bokeh.documents[0].get_model_by_name('{source}').data;
        const get = k => Array.from(d instanceof Map ? d.get(k) : d[k]);
        return [get('z_re'), get('z_im')];""")


def _expected(capsys, tmp_path, max_input: float, estimator: str | None = None) -> dict:
    """``segctrl design --json`` of the shipped LQR with that max_input (on that estimator)."""
    from segctrl.cli import main
    from segctrl.design import shipped_designs

    doc = tomllib.loads(shipped_designs()["lqr"].read_text())
    doc["controller"]["max_input"] = [max_input]
    from segctrl.toml_text import dumps

    path = tmp_path / "expected.toml"
    path.write_text(dumps(doc))
    assert main(["design", str(path), "--json", *(["--estimator", estimator] if estimator else [])]) == 0
    return json.loads(capsys.readouterr().out)


def _select(browser, cls: str, value: str) -> None:
    """Choose ``value`` in a Select as a user does."""
    from selenium.webdriver.support.ui import Select

    box = browser.execute_script(DEEP + f"return deep(document, '.{cls}').shadowRoot.querySelector('select');")
    Select(box).select_by_value(value)


def _margin_cells(rep: dict) -> str:
    return _cells(rep["margins"]["per_input"]["F_T"])


def _cells(m: dict) -> str:
    """The first cells of a margins table's F_T row, as the page prints them."""
    return (f"F_T{m['gain_margin_db']:.4g}{m['gain_margin_lower_db']:+.4g}{m['gain_margin_upper_db']:+.4g}"
            f"{m['phase_margin_deg']:.4g}{m['disk_margin']['alpha']:.4g}")


def test_change_a_weight_see_the_cli_values_and_save(browser, studio, capsys, tmp_path):
    from studio_support import wait_for

    browser.get(studio.url)
    start = _expected(capsys, tmp_path, 100.0)
    assert wait_for(lambda: _margin_cells(start) in (_text(browser, "studio-margins") or ""), 60), \
        _text(browser, "studio-margins")
    z0 = _poles(browser)
    assert z0[0] == [p["re"] for p in start["closed_loop_poles"]]

    _type(browser, "studio-controller-max_input", "[40.0]")
    want = _expected(capsys, tmp_path, 40.0)
    assert wait_for(lambda: _margin_cells(want) in (_text(browser, "studio-margins") or ""), 30), \
        (_text(browser, "studio-margins"), _text(browser, "studio-status"))
    assert wait_for(lambda: _poles(browser)[0] == [p["re"] for p in want["closed_loop_poles"]], 10)
    assert _poles(browser)[1] == [p["im"] for p in want["closed_loop_poles"]]
    assert _poles(browser) != z0
    assert f"{want['closed_loop_poles_abs_max']:.5f}" in _text(browser, "studio-margins")

    # a bad value: the command line's message next to the control, the design stays
    _type(browser, "studio-controller-max_input", "[-5]")
    assert wait_for(lambda: "must be > 0" in (_text(browser, "studio-error-controller-max_input") or ""), 30)
    assert "[controller] max_input[0] = -5.0: must be > 0" in _text(browser, "studio-error-controller-max_input")
    assert _margin_cells(want) in _text(browser, "studio-margins")

    # save, and the saved file reproduces the gains shown
    _type(browser, "studio-save-path", "tuned.toml")
    browser.execute_script(DEEP + "deep(document, '.studio-save').shadowRoot.querySelector('button').click();")
    assert wait_for(lambda: "saved" in (_text(browser, "studio-save-status") or ""), 30), \
        _text(browser, "studio-save-status")
    saved = studio.folder / "tuned.toml"
    doc = tomllib.loads(saved.read_text())
    assert doc["controller"]["max_input"] == [40.0] and doc["controller"]["type"] == "lqr"
    from segctrl.cli import main

    assert main(["design", str(saved), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["gains"] == want["gains"]

    # the estimator: switched to a Kalman filter, the loop on the sensors shows segctrl design's output_feedback
    _select(browser, "studio-estimator-type", "kalman")
    want_of = _expected(capsys, tmp_path, 40.0, "kalman")["output_feedback"]
    cells = _cells(want_of["margins"]["F_T"])
    assert wait_for(lambda: cells in (_text(browser, "studio-output_feedback") or ""), 60), \
        (_text(browser, "studio-output_feedback"), _text(browser, "studio-status"))
    zmax = max(abs(complex(p["re"], p["im"])) for p in want_of["closed_loop_poles"])
    assert f"max |z| = {zmax:.5f}" in _text(browser, "studio-output_feedback")
    want_re = [p["re"] for p in want_of["closed_loop_poles"]]
    assert wait_for(lambda: _poles(browser, "of_poles_source")[0] == want_re, 10)
    # its settings appeared; a bad one is refused with the command line's message
    # (a bounded number is a spinner that stops at its bound: the free-text channel list can be wrong)
    _type(browser, "studio-estimator-channels", "[]")
    assert wait_for(lambda: "at least one" in (_text(browser, "studio-error-estimator-channels") or ""), 30)
    assert "[estimator] kalman: channels: give at least one" in _text(browser, "studio-error-estimator-channels")
    _type(browser, "studio-sensors-gyro-bias", "0.02")
    _type(browser, "studio-estimator-force_noise", "30.0")
    _type(browser, "studio-save-path", "tuned-kalman.toml")
    assert wait_for(lambda: "force_noise = 30.0" in (_text(browser, "studio-toml") or ""), 60), \
        (_text(browser, "studio-toml"), _text(browser, "studio-status"))
    browser.execute_script(DEEP + "deep(document, '.studio-save').shadowRoot.querySelector('button').click();")
    assert wait_for(lambda: "tuned-kalman.toml" in (_text(browser, "studio-save-status") or ""), 30)
    saved = studio.folder / "tuned-kalman.toml"
    doc = tomllib.loads(saved.read_text())
    assert doc["estimator"] == {"type": "kalman", "force_noise": 30.0} and doc["sensors"] == {"gyro": {"bias": 0.02}}
    assert main(["design", str(saved), "--json"]) == 0
    tuned_of = json.loads(capsys.readouterr().out)["output_feedback"]
    assert tuned_of != want_of
    assert wait_for(lambda: _cells(tuned_of["margins"]["F_T"]) in (_text(browser, "studio-output_feedback") or ""),
                    60), _text(browser, "studio-output_feedback")

    # every resource came from the studio's own server; the console has no error
    resources = browser.execute_script("return performance.getEntriesByType('resource').map(e => e.name);")
    assert resources and all(r.startswith(studio.url) for r in resources), resources
    errors = [e for e in browser.get_log("browser") if e.get("level") in ("SEVERE", "ERROR")
              and "favicon.ico" not in e.get("message", "")]
    assert not errors, errors
