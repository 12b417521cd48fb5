"""The report's HTML renderer: escaping, cells, blocks; and the document model."""

from __future__ import annotations

import math

import pytest

from segctrl.report.document import (
    Failed,
    Figure,
    Paragraph,
    Section,
    SectionUnavailable,
    Table,
    Unavailable,
    missing_optional,
    optional_import,
)
from segctrl.report.html import format_cell, render_html

EVIL = '<script>alert("x")</script> & <img src=x onerror=alert(1)>'


def test_user_text_is_escaped_everywhere():
    sec = Section("s1", EVIL, [Paragraph(EVIL), Table([EVIL], [[EVIL]], caption=EVIL),
                               Unavailable(EVIL, EVIL), Failed(EVIL, EVIL),
                               Figure("k", EVIL, b"\x89PNG", ("figures/k.png",))])
    page = render_html(EVIL, [sec], meta=[EVIL], footer=EVIL)
    assert "<script>" not in page and "<img src=x" not in page
    assert "&lt;script&gt;alert(&quot;x&quot;)&lt;/script&gt; &amp; &lt;img src=x" in page


def test_page_is_self_contained():
    sec = Section("s", "t", [Figure("k", "cap", b"\x89PNG\r\n", ("figures/k.png", "figures/k.svg"))])
    page = render_html("T", [sec])
    assert 'src="data:image/png;base64,iVBORw0K' in page
    assert "http://" not in page and "https://" not in page
    assert '<link rel="icon" href="data:,">' in page  # no favicon request


@pytest.mark.parametrize(("value", "text"), [
    (None, "\u2014"), (True, "yes"), (1.23456789, "1.235"), (math.inf, "\u221e"), (math.nan, "n/a"),
    (complex(-1.5, 2.0), "-1.5 + 2j"), (complex(-1.5, -2.0), "-1.5 \u2212 2j"), (complex(3.0, 0.0), "3"),
    ("abc", "abc"), (7, "7"),
])
def test_format_cell(value, text):
    assert format_cell(value) == text


def test_part_turns_missing_optional_package_into_labelled_gap():
    sec = Section("s", "t")
    sec.part("gif", lambda: optional_import("not_a_package_xyz.sub"))
    sec.part("raised", lambda: (_ for _ in ()).throw(ModuleNotFoundError("no", name="imageio_xyz")))
    sec.part("data", lambda: (_ for _ in ()).throw(SectionUnavailable("samples = 0: skipped")))
    assert [type(b) for b in sec.blocks] == [Unavailable, Unavailable, Unavailable]
    assert "optional package 'not_a_package_xyz'" in sec.blocks[0].reason
    assert "optional package 'imageio_xyz'" in sec.blocks[1].reason
    assert sec.status == "unavailable"
    assert set(sec.summary["not_available"]) == {"gif", "raised", "data"}


def test_part_fails_on_a_missing_part_of_segctrl():
    def renamed():
        from segctrl.io import no_such_function  # noqa: F401

    sec = Section("s", "t")
    sec.part("renamed", renamed)
    sec.part("module", lambda: __import__("segctrl.not_a_module_xyz"))
    assert [type(b) for b in sec.blocks] == [Failed, Failed]
    assert "no_such_function" in sec.blocks[0].error and "not_a_module_xyz" in sec.blocks[1].error
    assert sec.status == "failed" and "not_available" not in sec.summary
    with pytest.raises(ImportError):
        Section("s", "t").part("renamed", renamed, strict=True)


def test_part_renders_errors_and_strict_reraises():
    sec = Section("s", "t")
    sec.part("broken", lambda: 1 / 0)
    assert isinstance(sec.blocks[0], Failed) and "ZeroDivisionError" in sec.blocks[0].error
    assert sec.status == "failed"
    with pytest.raises(ZeroDivisionError):
        Section("s", "t").part("broken", lambda: 1 / 0, strict=True)


def test_optional_import():
    import json

    assert optional_import("json") is json
    with pytest.raises(SectionUnavailable, match="optional package 'not_a_package_xyz'"):
        optional_import("not_a_package_xyz")
    with pytest.raises(ValueError, match="import segctrl's own modules plainly"):
        optional_import("segctrl.io")
    assert missing_optional(ImportError("x", name="segctrl.analysis")) is None
    assert missing_optional(ZeroDivisionError()) is None
