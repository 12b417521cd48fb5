"""The interactive design studio: tune a controller in the browser (``segctrl studio``).

:mod:`segctrl.studio.model` is the framework-free core (a design being edited and every
view it shows, computed by the functions the command line and the report use);
:mod:`segctrl.studio.app` the Bokeh page and :mod:`segctrl.studio.server` its server. Bokeh
is the optional extra ``studio`` (``pip install "segctrl[studio]"``); only the app and the
server import it. :func:`~segctrl.studio.jupyter.notebook` shows the same app in a Jupyter output cell.
"""

from __future__ import annotations

from segctrl.studio.jupyter import StudioNotebook, notebook
from segctrl.studio.model import StudioSession, compare, linear_views, quick_montecarlo, responses

__all__ = ["StudioNotebook", "StudioSession", "compare", "linear_views", "notebook", "quick_montecarlo", "responses"]
