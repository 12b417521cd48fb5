"""Serve the studio: a Bokeh server on the loopback interface, stopped cleanly by Ctrl-C.

The server listens on 127.0.0.1 unless another host is given; it serves Bokeh's own
JavaScript and CSS (resources mode "server", never a CDN) and the studio's reports under
``/reports/``. SIGINT or SIGTERM stops it: open pages are closed, report builds are
cancelled, and :func:`serve` returns.
"""

from __future__ import annotations

import errno
import ipaddress
import os
import signal
import socket
import sys
from collections.abc import Callable, Sequence
from typing import Any, TextIO

from segctrl.errors import ParameterError

__all__ = ["LOOPBACK", "StudioServer", "address_error", "check_address", "free_port", "is_loopback", "serve"]

LOOPBACK = "127.0.0.1"


def is_loopback(host: str) -> bool:
    """True for a loopback address or ``localhost``."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def address_error(exc: OSError, host: str, port: int, *, host_option: str = "--host",
                  port_option: str = "--port") -> ParameterError:
    """The user's error in one line for a server that cannot listen on ``host``:``port``.

    Parameters
    ----------
    exc : OSError
        What resolving the host or binding the port raised (``socket.gaierror`` included).
    host, port :
        The interface and TCP port asked for.
    host_option, port_option : str
        How the caller names them (the command's options, or a function's parameters).
    """
    code = exc.errno
    why = exc.strerror or str(exc)
    if isinstance(exc, socket.gaierror):
        return ParameterError(f"{host_option} {host!r}: the host name does not resolve ({why}): give an address or "
                              f"name of this machine, e.g. {LOOPBACK} (the default, this machine only) or 0.0.0.0 "
                              "(every interface)")
    if code == errno.EADDRINUSE:
        return ParameterError(f"{port_option} {port}: port {port} on {host} is already in use (another studio or "
                              f"server listens there): choose another with {port_option} N, or {port_option} 0 "
                              "for a free one")
    if code == errno.EADDRNOTAVAIL:
        return ParameterError(f"{host_option} {host!r}: not an address of this machine ({why}): give one of its "
                              f"interfaces, e.g. {LOOPBACK} (the default, this machine only) or 0.0.0.0 "
                              "(every interface)")
    if code in (errno.EACCES, errno.EPERM):
        return ParameterError(f"{port_option} {port}: no permission to listen on port {port} ({why}; ports below "
                              f"1024 need privileges): choose a port from 1024 to 65535, or {port_option} 0 for a "
                              "free one")
    return ParameterError(f"{host_option} {host!r} {port_option} {port}: cannot listen there: {why}")


def check_address(host: str, port: int, *, host_option: str = "--host", port_option: str = "--port") -> None:
    """Refuse, before any work, an interface and port the server could not listen on.

    The host must resolve and be this machine's, and the port must be free there: the check binds
    the sockets the server would (:func:`tornado.netutil.bind_sockets`, as Bokeh's server does)
    and closes them at once. Port 0 (a free one) only checks the host.

    Raises
    ------
    ParameterError
        An empty host, a host that does not resolve or is not this machine's, a port outside
        [0, 65535], in use or not allowed (:func:`address_error`), naming the option and the value.
    """
    if not host.strip():
        raise ParameterError(f"{host_option} {host!r}: empty: give an address or name of this machine, e.g. "
                             f"{LOOPBACK} (the default, this machine only) or 0.0.0.0 (every interface)")
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise ParameterError(f"{port_option} {port!r}: must be an integer in [0, 65535] (0 picks a free one)")
    from tornado.netutil import bind_sockets

    try:
        sockets = bind_sockets(port, host)
    except OSError as exc:  # socket.gaierror included
        raise address_error(exc, host, port, host_option=host_option, port_option=port_option) from None
    for s in sockets:
        s.close()


def free_port(host: str = LOOPBACK) -> int:
    """A TCP port free on ``host`` right now."""
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


class StudioServer:
    """The studio's Bokeh server (not yet started).

    Parameters
    ----------
    app : callable
        ``(doc) -> None``, from :func:`segctrl.studio.app.studio_app`.
    port : int
        TCP port; 0 picks a free one.
    host : str
        Interface to listen on (default loopback).
    reports_dir : path, optional
        Folder served under ``/reports/``.
    """

    def __init__(self, app: Callable[[Any], None], *, port: int = 0, host: str = LOOPBACK,
                 reports_dir: str | os.PathLike[str] | None = None) -> None:
        from bokeh.application import Application
        from bokeh.application.handlers.function import FunctionHandler
        from bokeh.server.server import Server
        from bokeh.settings import settings
        from tornado.web import StaticFileHandler

        settings.resources.set_value("server")  # BokehJS and its CSS from this server, never a CDN
        self.host = host
        self.port = port or free_port(host if host != "localhost" else LOOPBACK)
        names = {host, f"{host}:{self.port}", f"{LOOPBACK}:{self.port}", f"localhost:{self.port}"}
        extra = []
        if reports_dir is not None:  # created by the first report; until then /reports/ answers 404
            extra.append((r"/reports/(.*)", StaticFileHandler, {"path": str(reports_dir)}))
        self.server = Server({"/": Application(FunctionHandler(app))}, port=self.port, address=host,
                             allow_websocket_origin=sorted(names), extra_patterns=extra, num_procs=1)
        self.io_loop = self.server.io_loop

    @property
    def url(self) -> str:
        """The page's address."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    def bound_addresses(self) -> list[tuple[str, int]]:
        """(address, port) of every listening socket."""
        http = self.server._http  # the tornado HTTPServer Bokeh made
        return [s.getsockname()[:2] for s in http._sockets.values()]

    def start(self) -> None:
        """Start listening (the IO loop runs it once started)."""
        self.server.start()

    def stop(self) -> None:
        """Stop the server and its IO loop (call on the loop's thread)."""
        self.server.stop()
        self.io_loop.stop()


def serve(app: Callable[[Any], None], *, port: int = 0, host: str = LOOPBACK, open_browser: bool = True,
          reports_dir: str | os.PathLike[str] | None = None, stream: TextIO | None = None,
          on_ready: Callable[[StudioServer], None] | None = None, handle_signals: Sequence[int] | None = None
          ) -> int:
    """Serve the studio until SIGINT/SIGTERM; returns 0 after a clean stop.

    Parameters
    ----------
    app : callable
        The Bokeh app function.
    port, host, reports_dir :
        See :class:`StudioServer`.
    open_browser : bool
        Open the page in the default browser.
    stream : file, optional
        Where the address and the stop message go (stderr by default).
    on_ready : callable, optional
        Called with the server once it listens.
    handle_signals : sequence of int, optional
        Signals that stop the server (default SIGINT and SIGTERM; only in the main thread).

    Raises
    ------
    ParameterError
        The server cannot listen on ``host``:``port`` (:func:`address_error`: a port in use, a host
        that is not this machine's or does not resolve).
    """
    out = stream if stream is not None else sys.stderr
    try:
        srv = StudioServer(app, port=port, host=host, reports_dir=reports_dir)
    except OSError as exc:  # taken since the check (check_address), or the host stopped resolving
        raise address_error(exc, host, port) from None
    srv.start()
    sigs = list(handle_signals) if handle_signals is not None else [signal.SIGINT, signal.SIGTERM]
    previous = {}

    def stop_from_signal(signum: int, _frame: Any) -> None:
        srv.io_loop.add_callback_from_signal(srv.stop)

    for sig in sigs:
        previous[sig] = signal.signal(sig, stop_from_signal)
    try:
        print(f"segctrl studio: serving at {srv.url} (Ctrl-C stops)", file=out, flush=True)
        if on_ready is not None:
            on_ready(srv)
        if open_browser:
            import webbrowser

            srv.io_loop.add_callback(lambda: webbrowser.open(srv.url))
        srv.io_loop.start()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        close_all = getattr(app, "close_all", None)
        if close_all is not None:
            close_all()
    print("segctrl studio: stopped", file=out, flush=True)
    return 0
