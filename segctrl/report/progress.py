"""A small progress display for the report build, on stderr.

On a terminal one line is rewritten in place (``[ 3/12] Table 2 reproduction  4.1 s``);
otherwise one line per finished section; nothing when quiet (``--json``).
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["Progress"]


class Progress:
    """Progress of ``total`` steps.

    Parameters
    ----------
    total : int
        Number of steps.
    stream : file, optional
        Where to write (stderr by default).
    quiet : bool
        Write nothing.
    """

    def __init__(self, total: int, *, stream: TextIO | None = None, quiet: bool = False) -> None:
        self.total = max(int(total), 1)
        self.stream = stream if stream is not None else sys.stderr
        self.quiet = quiet
        self.done = 0
        self.t0 = time.perf_counter()
        self._step_t0 = self.t0
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.timings: dict[str, float] = {}
        #: CPU seconds of this process per step (its threads included; not the worker processes').
        self.cpu_timings: dict[str, float] = {}
        self._step_cpu0 = time.process_time()

    def _write(self, text: str, *, final: bool) -> None:
        if self.quiet:
            return
        if self._tty:
            self.stream.write("\r\x1b[2K" + text + ("\n" if final else ""))
        elif final:
            self.stream.write(text + "\n")
        self.stream.flush()

    def start(self, label: str) -> None:
        """A step begins (shown on a terminal only)."""
        self._step_t0 = time.perf_counter()
        self._step_cpu0 = time.process_time()
        self._label = label
        self._write(f"[{self.done + 1:>2}/{self.total}] {label} ...", final=False)

    def finish(self, label: str, status: str = "ok") -> None:
        """A step ended with ``status`` ("ok", "not available", "failed", ...)."""
        self.done += 1
        dt = time.perf_counter() - self._step_t0
        self.timings[label] = dt
        self.cpu_timings[label] = time.process_time() - self._step_cpu0
        total = time.perf_counter() - self.t0
        st = "" if status == "ok" else f"  [{status}]"
        self._write(f"[{self.done:>2}/{self.total}] {label}  {dt:.1f} s (total {total:.1f} s){st}", final=True)

    def message(self, text: str) -> None:
        """A free line (e.g. where the report was written)."""
        if not self.quiet:
            self.stream.write(text + "\n")
            self.stream.flush()
