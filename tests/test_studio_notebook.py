"""The studio inside Jupyter, for real: a small notebook executed headlessly on an IPython kernel
(nbclient) shows the app with :func:`segctrl.studio.jupyter.notebook`, a client loads it as the cell's
output does, and the page's document is checked inside the kernel: its views are computed
(the margins ``segctrl design`` prints), the server listens on the loopback interface only and
nothing comes from a CDN. Skips, with the reason, without nbclient, ipykernel or Bokeh."""

from __future__ import annotations

import json
import re

import pytest

for _module, _extra in (("nbclient", "test"), ("nbformat", "test"), ("ipykernel", "test"), ("bokeh", "studio")):
    pytest.importorskip(_module, reason=f"{_module} is not installed: pip install 'segctrl[{_extra}]'")

SHOW = """\
from segctrl.studio import notebook
nb = notebook("lqr", notebook_url="localhost:8888")
"""

CHECK = """\
import asyncio, json
from tornado.httpclient import AsyncHTTPClient

# what the cell's output script does in a browser: ask the kernel's server for the app
url = (f"{nb.url}autoload.js?bokeh-autoload-element=cell&bokeh-app-path=/&bokeh-absolute-url={nb.url}"
       "&resources=none")
body = (await AsyncHTTPClient().fetch(url)).body.decode()
for _ in range(1200):       # the page computes on its worker threads; the kernel's loop delivers the views
    if nb.pages and nb.pages[0].margins.text and nb.pages[0].views is not None:
        break
    await asyncio.sleep(0.1)
page = nb.pages[0]
print("RESULT " + json.dumps({
    "port": nb.port,
    "sockets": [list(s.getsockname()[:2]) for s in nb.server._http._sockets.values()],
    "models": {n: page.doc.get_model_by_name(n) is not None for n in ("poles", "bode_mag", "nyquist", "margins",
                                                                       "estimator.type", "controller.max_input")},
    "margins": page.margins.text,
    "status": page.status.text,
    "autoload_urls": sorted(set(re.findall(r"https?://[^\\s\\"'<>]+", body))),
}))
"""

STOP = """\
nb.stop()
print("STOPPED", len(nb.pages))
"""


def _stdout(cell) -> str:
    return "".join(o.get("text", "") for o in cell.outputs if o.get("output_type") == "stream")


def test_the_studio_runs_in_a_jupyter_kernel(tmp_path, monkeypatch):
    import nbformat
    from jupyter_client.kernelspec import find_kernel_specs
    from nbclient import NotebookClient
    from studio_support import SOURCE_ROOT

    from segctrl.design import load_design
    from segctrl.design_analysis import analyze_design

    if "python3" not in find_kernel_specs():
        pytest.skip("no python3 Jupyter kernel spec (python -m ipykernel install --user)")
    monkeypatch.setenv("PYTHONPATH", SOURCE_ROOT)     # the kernel imports the segctrl under test
    book = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(c) for c in (SHOW, "import re\n" + CHECK,
                                                                                   STOP)])
    NotebookClient(book, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    show, check, stop = book.cells

    # the cell shows the app: BokehJS inlined, then the script that loads the app from the kernel's server
    outputs = [json.dumps(o.get("data", {})) for o in show.outputs if o.get("output_type") == "display_data"]
    assert len(outputs) == 2, show.outputs
    result = json.loads(_stdout(check).split("RESULT ", 1)[1])
    port = result["port"]
    assert f"localhost:{port}/autoload.js" in outputs[1] and "resources=none" in outputs[1]
    loader = json.loads(outputs[0])["application/javascript"]
    assert re.findall(r"const (?:js_urls|css_urls) = \[[^\]]*\]", loader) == ["const js_urls = []",
                                                                            "const css_urls = []"]  # no CDN
    assert len(loader) > 500_000                                        # BokehJS itself, inlined

    # the server listens on loopback only; the app's script asks for nothing outside it
    assert result["sockets"] and all(host == "127.0.0.1" and p == port for host, p in result["sockets"])
    assert all(re.match(rf"http://(localhost|127\.0\.0\.1):{port}/", u) for u in result["autoload_urls"]), \
        result["autoload_urls"]

    # the page was built in the kernel and computed its views: segctrl design's margins
    assert all(result["models"].values()), result["models"]
    m = analyze_design(load_design("lqr")).margins["per_input"]["F_T"]
    assert f"<td>{m['phase_margin_deg']:.4g}</td>" in result["margins"], (result["margins"], result["status"])
    assert f"<td>{m['gain_margin_lower_db']:+.4g}</td>" in result["margins"]
    assert _stdout(stop).strip() == "STOPPED 1"
