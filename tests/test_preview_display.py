"""The notebook preview's display (issue 22, item 12): backend detection, the fallback note,
the key-frame strip as an image without ``%matplotlib inline``.

The live-kernel check in Chromium is in ``tests/test_preview_browser.py``.
"""

from __future__ import annotations

import warnings

import numpy as np

import analysis.render.previews as previews

SIZE = (96, 72)


def test_trame_backend_is_found_through_pyvista_entry_points(monkeypatch):
    import importlib.metadata as md

    # the oracle: pyvista's own lookup of the handler it would use for "trame"
    from pyvista.jupyter import _get_custom_backend_handler

    assert previews.trame_available() == (_get_custom_backend_handler("trame") is not None)
    assert previews.trame_available(), "trame-pyvista is a dependency (pyproject.toml)"
    monkeypatch.setattr(md, "entry_points", lambda **kw: [])
    assert not previews.trame_available()  # trame alone, without the handler, is not enough


class _FallingBack:
    """pyvista's show() without a trame handler: a warning and a static image, no error."""

    def show(self, **kw):
        from IPython.display import Image

        warnings.warn('No handler registered for notebook backend "trame".\n\nFalling back to '
                      "a static output.", UserWarning)
        return Image(data=b"\x89PNG\r\n\x1a\n", format="png")


class _Live:
    def show(self, **kw):
        assert kw == {"jupyter_backend": "trame", "return_viewer": True}
        return "widget"


def test_fallback_note_fires_when_show_falls_back(capsys, monkeypatch):
    shown = []
    monkeypatch.setattr("IPython.display.display", lambda obj: shown.append(obj))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # pyvista's own warning must not reach the user
        assert previews.show_interactive(_FallingBack()) is False
    out = capsys.readouterr().out
    assert out == previews.TRAME_MISSING_NOTE + "\n" and not shown
    assert previews.show_interactive(_Live()) is True and shown == ["widget"]
    assert capsys.readouterr().out == ""


def test_preview_prints_the_note_once_when_pyvista_falls_back(capsys, monkeypatch):
    monkeypatch.setattr(previews, "_in_live_kernel", lambda: True)
    monkeypatch.setattr(previews, "trame_available", lambda: True)
    monkeypatch.setattr(previews, "interactive_plotter", lambda *a, **k: (_FallingBack(), None))
    fig = previews.preview(np.zeros((4, 3)), n_key=2, size=SIZE)
    assert capsys.readouterr().out == previews.TRAME_MISSING_NOTE + "\n"
    assert len(fig.axes) == 2


def test_strip_shows_as_an_image_without_matplotlib_inline():
    from IPython.core.formatters import DisplayFormatter

    fmt = DisplayFormatter()  # a fresh front end: no inline backend registered
    fig = previews.preview(np.zeros((6, 3)), n_key=3, size=SIZE, interactive=False)
    data, _ = fmt.format(fig)
    assert data["image/png"][:8] == b"\x89PNG\r\n\x1a\n"
    from matplotlib.figure import Figure

    plain, _ = fmt.format(Figure())
    assert "image/png" not in plain and plain["text/plain"].startswith("<Figure size")
    strip = previews.pattern_strip([np.zeros((3, 3))], n_key=2, size=SIZE)
    assert "image/png" in fmt.format(strip)[0]
