"""The studio inside a Jupyter notebook: the same Bokeh app, shown in an output cell.

Bokeh's documented embedding of a server app (``bokeh.io.output_notebook`` then
``bokeh.io.show(app)``) starts a Bokeh server in the kernel and shows the page in the cell;
:func:`notebook` does that with the studio's app, on the loopback interface only and with
BokehJS inlined into the notebook (no CDN: it works offline).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from segctrl.studio.app import studio_app
from segctrl.studio.server import LOOPBACK, check_address

__all__ = ["StudioNotebook", "notebook"]


@dataclass
class StudioNotebook:
    """The studio shown in a notebook cell.

    Attributes
    ----------
    app : callable
        The Bokeh app function (:func:`segctrl.studio.app.studio_app`); ``app.pages`` holds
        one :class:`~segctrl.studio.app.StudioPage` per view of the cell.
    server : bokeh.server.server.Server
        The server Bokeh started in the kernel.
    """

    app: Callable[[Any], None]
    server: Any

    @property
    def port(self) -> int:
        """The server's TCP port (on 127.0.0.1)."""
        return int(self.server.port)

    @property
    def url(self) -> str:
        """The app's address on the kernel's machine."""
        return f"http://127.0.0.1:{self.port}/"

    @property
    def pages(self) -> list[Any]:
        """The pages shown so far (one per browser view of the cell)."""
        return list(getattr(self.app, "pages", []))

    def stop(self) -> None:
        """Close the pages and stop the server (the cell's view stops updating)."""
        close_all = getattr(self.app, "close_all", None)
        if close_all is not None:
            close_all()
        self.server.stop()


def notebook(design: Any = None, *, notebook_url: str | Callable[[int | None], str] = "localhost:8888",
             port: int = 0, start_dir: str | os.PathLike[str] | None = None, baseline: Any = None,
             report_args: Sequence[str] = ()) -> StudioNotebook:
    """Show the design studio in the current Jupyter output cell.

    Parameters
    ----------
    design, baseline : Design, str, path or None
        See :class:`~segctrl.studio.model.StudioSession` (default: the shipped LQR).
    notebook_url : str or callable
        The notebook server's address as the browser sees it (Bokeh's ``notebook_url``:
        ``"localhost:8888"`` by default; a callable for a proxy such as JupyterHub).
    port : int
        The studio server's port; 0 picks a free one.
    start_dir : path, optional
        Where Save and Report write (default: the kernel's current directory).
    report_args : sequence of str
        Extra ``segctrl report`` options of the Report button.

    Returns
    -------
    StudioNotebook
        The app and the server running in the kernel (``.stop()`` stops it).

    Raises
    ------
    SegctrlError
        A design that does not load, or a port in use (before anything is shown).
    """
    from bokeh.io import output_notebook, show
    from bokeh.io.state import curstate
    from bokeh.resources import INLINE

    check_address(LOOPBACK, port, host_option="address", port_option="port")  # a port in use: one line
    app = studio_app(design, start_dir=start_dir, baseline=baseline, report_args=report_args)
    output_notebook(resources=INLINE, hide_banner=True)   # BokehJS into the notebook itself, not from a CDN
    servers = curstate().uuid_to_server
    before = set(servers)
    show(app, notebook_url=notebook_url, port=port, address=LOOPBACK)
    (new,) = set(servers) - before
    return StudioNotebook(app=app, server=servers[new])
