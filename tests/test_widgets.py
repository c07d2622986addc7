"""Tests of rgsiam.widgets: each explorer builds, redraws when a control changes, and rejects bad inputs."""

import matplotlib

matplotlib.use("Agg")

import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import ipywidgets  # noqa: E402,F401  (a declared dependency: fail, do not skip, without it)
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

from rgsiam import widgets  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from test_plots import FakePairs, fake_pred  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    plt.close("all")  # an earlier test module's open figure must not count as one an explorer left open
    yield
    plt.close("all")


def test_orientation_explorer_updates_and_shows_gimbal_lock():
    box = widgets.orientation_explorer()
    assert box.n_updates == 1 and "q (w, x, y, z)" in box.info and "rank of" in box.info
    assert "GIMBAL LOCK" not in box.info
    first = box.figure
    box.controls["yaw"].value = 0.0
    box.controls["pitch"].value = 0.0
    box.controls["roll"].value = 0.0
    assert box.n_updates == 4 and box.figure is not first
    assert "(+1.0000, +0.0000, +0.0000, +0.0000)" in box.info  # identity quaternion, w first
    box.controls["pitch"].value = 90.0
    assert "GIMBAL LOCK" in box.info and "rank of (yaw, pitch, roll) -> R: 2" in box.info
    assert not plt.get_fignums()  # figures are closed after display


def test_margin_explorer():
    box = widgets.margin_explorer(alpha=10.0, d_x=0.1, d_q=0.05)
    assert "= 0.600" in box.info
    box.controls["alpha"].value = 0.0
    assert "= 0.100" in box.info and box.n_updates == 2
    assert "α = 0" in box.figure.axes[0].get_title()
    with pytest.raises(ValueError, match=r"α must be in \[0, 500\], got 1000"):
        widgets.margin_explorer(alpha=1000)
    with pytest.raises(ValueError, match="pitch"):
        widgets.orientation_explorer(pitch=120)


def test_pair_browser():
    ds = FakePairs(4)
    box = widgets.pair_browser(ds)
    assert box.info.startswith("pair 0: current 0, reference 1")
    box.controls["index"].value = 2
    assert box.info.startswith("pair 2: current 2, reference 3") and "angle" in box.info
    assert box.figure.axes[0].get_title().startswith("2 -> 3:")
    with pytest.raises(ValueError):
        widgets.pair_browser(ds, index=9)


def test_trajectory_viewer():
    pred = fake_pred(20)
    box = widgets.trajectory_viewer(pred)
    box.controls["frame"].value = 7
    assert "frame 7:" in box.info and box.n_updates == 2
    assert box.controls["frame"].max == 19
    with pytest.raises(ValueError):
        widgets.trajectory_viewer({"x": [1]})
    with pytest.raises(ValueError):
        widgets.trajectory_viewer(pred, frame=20)


def test_explorer_displays_a_static_png_and_no_text_repr(monkeypatch):
    """A saved notebook shows the explorer's figure as it is displayed (a safe PNG), never the widget's VBox(...)
    text; a control changed from code before the box is displayed shows in that PNG (notebook 02's pair browser,
    moved to pair 39 in the cell that displays it)."""
    import base64

    box = widgets.orientation_explorer()
    first = box.static_png
    assert first.startswith(b"\x89PNG")
    data = box._repr_mimebundle_()
    assert set(data) == {"application/vnd.jupyter.widget-view+json", "image/png"}
    assert base64.b64decode(data["image/png"]) == first
    shown = []
    monkeypatch.setattr(widgets, "display", lambda obj, raw=False: shown.append((obj, raw)))
    box._ipython_display_()  # what a cell ending in the explorer stores: the raw bundle, no text/plain
    assert shown == [(data, True)]
    box.controls["yaw"].value = 0.0  # a redraw replaces the static figure with the new one
    assert box.static_png.startswith(b"\x89PNG") and box.static_png != first
    assert box.static_png == widgets._png(box.figure, box.info)


def test_static_png_holds_the_text_panel_and_is_encoded_once_per_redraw(monkeypatch):
    """A reader without a kernel sees the text panel (quaternion, matrix, read-back) under the figure: the PNG is
    taller than the figure alone by about the panel's seven lines, and the figure is left without the text. The
    PNG is encoded when asked for, once per redraw, not on every slider move."""
    import io

    from PIL import Image

    box = widgets.orientation_explorer()
    assert box.info.count("\n") == 6  # seven lines: q, "R =", three rows, the read-back, the Jacobian rank
    with_text = Image.open(io.BytesIO(box.static_png)).size
    assert Image.open(io.BytesIO(widgets._png(box.figure))).size == (360, 360)  # 5 x 5 inches at 72 dpi
    buf = io.BytesIO()
    box.figure.savefig(buf, format="png", dpi=72, bbox_inches="tight")  # the figure alone, cropped alike
    alone = Image.open(buf).size
    assert with_text[1] - alone[1] > 7 * 8  # seven lines of 8-point text at 72 dpi, and more
    assert not box.figure.texts  # the panel's text was removed from the figure after saving
    calls = []
    real = widgets._png
    monkeypatch.setattr(widgets, "_png", lambda fig, text="": calls.append(text) or real(fig, text))
    for yaw in (1.0, 2.0, 3.0):
        box.controls["yaw"].value = yaw
    assert calls == []  # three redraws, nothing encoded
    png = box.static_png
    assert box.static_png is png and calls == [box.info]  # encoded once, for the latest figure and text
    assert box.figure.axes[0].get_title().startswith("yaw 3°")  # the latest figure, not the first
    assert widgets.Explorer().static_png == b""  # an explorer never drawn has no picture


def test_text_panel_is_html_escaped():
    """The panel is HTML: the gimbal-lock warning's "<-" (and any "<" or "&") is escaped, not parsed as a tag."""
    box = widgets.orientation_explorer(pitch=90.0)
    panel = next(c for c in box.children if isinstance(c, ipywidgets.HTML) and c.value.startswith("<pre>"))
    assert "&lt;- GIMBAL LOCK" in panel.value and "<- GIMBAL" not in panel.value


def test_trajectory_viewer_highlights_the_selected_frame_and_its_prediction():
    pred = fake_pred(20)
    box = widgets.trajectory_viewer(pred)
    box.controls["frame"].value = 7
    assert box.figure.axes[0].texts[-1].get_text().startswith("frame 7: ")  # the figure marks frame 7, not 0
    assert f"predicted ({', '.join(f'{v:+.3f}' for v in pred['x_pred'][7].tolist())}) m" in box.info


def test_orientation_explorer_reads_yaw_as_a_turn_about_z_and_margin_explorer_shows_the_hinge_zero():
    box = widgets.orientation_explorer(yaw=90.0, pitch=0.0, roll=0.0)
    assert "q (w, x, y, z) = (+0.7071, +0.0000, +0.0000, +0.7071)" in box.info
    box = widgets.margin_explorer(alpha=100.0, d_x=0.1, d_q=0.05)  # margin 5.1, beyond the default d_max of 3
    assert box.figure.axes[0].get_lines()[0].get_xdata().max() >= 5.1
