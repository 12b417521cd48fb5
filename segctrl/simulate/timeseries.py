"""The table form shared by the time-response results (open loop and closed loop).

A result holding ``t``, ``states`` and ``inputs`` with their names gets its pandas and
CSV exports from one column table (:meth:`TimeSeriesTable._columns`); a result with more
columns (the closed loop's lean, command and measurements) extends that table.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from segctrl.io import atomic_write_text

__all__ = ["TimeSeriesTable"]


class TimeSeriesTable:
    """Mixin: ``to_pandas`` and ``to_csv`` of a result with ``t``, ``states``, ``inputs`` and their names.

    The subclass (a dataclass) provides ``t`` (k,), ``states`` (k, ns), ``inputs`` (k, 2),
    ``state_names`` and ``input_names``.
    """

    t: NDArray[np.float64]
    states: NDArray[np.float64]
    inputs: NDArray[np.float64]
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]

    def _columns(self) -> dict[str, NDArray[np.float64]]:
        """Column name -> array of shape (k,): t, the states, the inputs (subclasses append)."""
        data: dict[str, NDArray[np.float64]] = {"t": self.t}
        data.update({n: self.states[:, i] for i, n in enumerate(self.state_names)})
        data.update({n: self.inputs[:, i] for i, n in enumerate(self.input_names)})
        return data

    def to_pandas(self) -> Any:
        """DataFrame: t, the states and inputs by name (x, x_dot, theta, theta_dot, F_T, beta), then the
        result's further columns."""
        import pandas as pd

        return pd.DataFrame(self._columns())

    def to_csv(self, path: str) -> None:
        """Write the columns of :meth:`to_pandas` as CSV (a header line, full float precision), atomically."""
        data = self._columns()
        cols = np.column_stack(list(data.values()))
        lines = [",".join(data)] + [",".join(repr(float(v)) for v in row) for row in cols]
        atomic_write_text(path, "\n".join(lines) + "\n")
