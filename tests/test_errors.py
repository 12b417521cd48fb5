"""The error hierarchy, errors naming an unwritable path, and JSON-ready values (segctrl.io)."""

import math

import numpy as np
import pytest

from segctrl.errors import ControllerError, DesignError, FileAccessError, ParameterError, SegctrlError, suggest
from segctrl.io import atomic_write_text, to_jsonable


def test_user_errors_are_segctrl_errors():
    for cls in (ParameterError, DesignError, ControllerError):
        assert issubclass(cls, SegctrlError) and issubclass(cls, ValueError)
    assert issubclass(FileAccessError, SegctrlError) and issubclass(FileAccessError, OSError)


def test_suggest():
    assert suggest("rider_mas", ["rider_mass", "base_mass"]) == " (did you mean 'rider_mass'?)"
    assert suggest("zzz", ["rider_mass"]) == ""


def test_unwritable_path_is_named(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    target = blocker / "out.csv"
    with pytest.raises(FileAccessError, match=r"file '.*file/out\.csv' cannot be written"):
        atomic_write_text(target, "a")
    with pytest.raises(FileAccessError, match="is a directory"):
        atomic_write_text(tmp_path, "a")
    atomic_write_text(tmp_path / "sub" / "ok.txt", "a")
    assert (tmp_path / "sub" / "ok.txt").read_text() == "a"
    assert [p.name for p in (tmp_path / "sub").iterdir()] == ["ok.txt"]  # no temporary file left


def test_to_jsonable():
    out = to_jsonable({"a": np.float64(1.5), 2: [np.int64(3), np.bool_(True)], "c": complex(1, -2),
                       "n": math.nan, "i": -math.inf, "arr": np.arange(2)})
    assert out == {"a": 1.5, "2": [3, True], "c": {"re": 1.0, "im": -2.0}, "n": None, "i": "-inf", "arr": [0, 1]}
    from segctrl.cli.common import to_jsonable as cli_to_jsonable

    assert cli_to_jsonable is to_jsonable
