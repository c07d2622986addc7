"""ipywidgets explorers for the notebooks. They only wire controls to figure functions of :mod:`rgsiam.plots`.

Each function returns an ``ipywidgets.VBox`` (controls, a text panel, an output area) that JupyterLab displays
when it is the last expression of a cell. The box also carries plain Python attributes so code and tests can
drive it without a browser: ``box.controls`` (name -> widget), ``box.figure`` (the latest Figure), ``box.info``
(the latest text), ``box.n_updates`` and ``box.update()``. Changing a control's ``value`` redraws at once.

Saved notebooks open clean: an explorer displays (``_ipython_display_``, a raw display) as one output whose bundle
holds the widget view and a static PNG of its latest figure with its text panel below it (``box.static_png``,
encoded when displayed, not on every redraw), and no ``text/plain``. JupyterLab renders the live widget when the
kernel (or trusted saved widget state) has the model; an untrusted notebook, GitHub or nbviewer picks the PNG, the
richest safe type, instead of the widget's raw ``VBox(children=...)`` text. Strict nbval skips both the
widget-view and image/png types, so the cell's stored output and a fresh run compare equal.
"""

from __future__ import annotations

import base64
import html
import io
import textwrap
from collections.abc import Callable, Mapping

import ipywidgets as W
import matplotlib.pyplot as plt
import torch
from IPython.display import display

from rgsiam import plots
from rgsiam.geometry import euler_to_quat, gimbal_lock_demo, quat_to_euler, quat_to_matrix

__all__ = ["Explorer", "orientation_explorer", "margin_explorer", "pair_browser", "trajectory_viewer"]


class Explorer(W.VBox):
    """A VBox displayed as the widget view plus a static PNG of its latest figure and text (no text/plain)."""

    figure = None
    info = ""
    n_updates = 0
    _png_cache: tuple = (-1, b"")

    @property
    def static_png(self) -> bytes:
        """The latest figure with the text panel under it, as PNG bytes (``b""`` before the first draw); encoded
        once per redraw, when first asked for."""
        if self.figure is None:
            return b""
        if self._png_cache[0] != self.n_updates:
            self._png_cache = (self.n_updates, _png(self.figure, self.info))
        return self._png_cache[1]

    def _repr_mimebundle_(self, **kwargs):
        data = super()._repr_mimebundle_(**kwargs) or {}
        data.pop("text/plain", None)
        if self.static_png:
            data["image/png"] = base64.b64encode(self.static_png).decode("ascii")
        return data

    def _ipython_display_(self):
        # IPython adds a text/plain repr to any mimebundle; a raw display stores exactly the bundle above
        display(self._repr_mimebundle_(), raw=True)


def _png(fig, text: str = "") -> bytes:
    """``fig`` as PNG bytes at 72 dpi, with ``text`` (the explorer's panel) in 8-point monospace below the axes,
    its lines wrapped to the figure's width (a character is about 0.6 em wide). With text the picture is cropped
    to what is drawn (``bbox_inches="tight"``), so that the panel below the figure is kept. The figure is left as
    it was; it may already be closed in pyplot (``savefig`` draws on its own canvas)."""
    width = max(40, int(fig.get_figwidth() * 72 / (0.6 * 8)))
    text = "\n".join(textwrap.fill(line, width, subsequent_indent="    ") or line for line in text.splitlines())
    note = fig.text(0.02, 0.0, text, ha="left", va="top", family="monospace", fontsize=8) if text else None
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=72, bbox_inches="tight" if note else None)
    finally:
        if note is not None:
            note.remove()
    return buf.getvalue()


def _explorer(controls: Mapping[str, W.Widget], render: Callable[..., tuple], title: str = "") -> Explorer:
    """An Explorer that calls ``render(**values) -> (figure, text)`` now and whenever a control's value changes."""
    out, text = W.Output(), W.HTML()
    children = ([W.HTML(f"<b>{title}</b>")] if title else []) + [*controls.values(), text, out]
    box = Explorer(children)
    box.controls = dict(controls)

    def update(_change=None):
        fig, info = render(**{k: c.value for k, c in controls.items()})
        box.figure, box.info = fig, info  # the latest figure and text: what a cell that ends in the box stores
        text.value = f"<pre>{html.escape(info)}</pre>"
        with out:
            out.clear_output(wait=True)
            display(fig)
        plt.close(fig)  # displayed (or recorded) once; never left open in pyplot
        box.n_updates += 1

    for c in controls.values():
        c.observe(update, names="value")
    box.update = update
    update()
    return box


def _slider(description: str, value: float, lo: float, hi: float, step: float) -> W.FloatSlider:
    """A float slider starting at ``value``; a start outside ``[lo, hi]`` is refused (ipywidgets would clamp it
    without a word, showing another value than the one asked for)."""
    if not lo <= value <= hi:
        raise ValueError(f"{description} must be in [{lo:g}, {hi:g}], got {value:g}")
    return W.FloatSlider(value=value, min=lo, max=hi, step=step, description=description, continuous_update=False,
                         style={"description_width": "initial"}, layout=W.Layout(width="420px"))


def _fmt_matrix(R: torch.Tensor) -> str:
    return "\n".join("  [" + "  ".join(f"{v:+.3f}" for v in row) + "]" for row in R.tolist())


def orientation_explorer(yaw: float = 30.0, pitch: float = 20.0, roll: float = 10.0) -> Explorer:
    """Euler sliders (degrees; intrinsic Z-Y'-X'' as :func:`rgsiam.geometry.euler_to_quat`) driving a camera
    frustum, with the quaternion (w, x, y, z), the rotation matrix, and the Euler angles read back. At
    pitch = +-90 the read-back differs from the sliders (gimbal lock: yaw and roll turn about one axis) and the
    Jacobian of (yaw, pitch, roll) -> R drops to rank 2."""
    controls = {"yaw": _slider("yaw (°)", yaw, -180, 180, 1), "pitch": _slider("pitch (°)", pitch, -90, 90, 1),
                "roll": _slider("roll (°)", roll, -180, 180, 1)}

    def render(yaw, pitch, roll):
        e = torch.deg2rad(torch.tensor([yaw, pitch, roll], dtype=torch.float64))
        q = euler_to_quat(e)
        back = torch.rad2deg(quat_to_euler(q)).tolist()
        lock = gimbal_lock_demo(pitch_deg=pitch, yaw_deg=yaw, roll_deg=roll)
        info = (f"q (w, x, y, z) = ({', '.join(f'{v:+.4f}' for v in q.tolist())})\n"
                f"R =\n{_fmt_matrix(quat_to_matrix(q))}\n"
                f"Euler read back from q: yaw {back[0]:.1f}°, pitch {back[1]:.1f}°, roll {back[2]:.1f}°\n"
                f"Jacobian rank of (yaw, pitch, roll) -> R: {lock['jacobian_rank']}")
        if lock["jacobian_rank"] < 3:
            info += ("  <- GIMBAL LOCK: yaw and roll now turn about the same axis; "
                     f"(yaw, roll) shifted together by 25° gives the same R (max diff {lock['max_abs_diff']:.1e})")
        fig = plots.camera_figure(q, title=f"yaw {yaw:.0f}°, pitch {pitch:.0f}°, roll {roll:.0f}°")
        return fig, info

    return _explorer(controls, render, "Orientation explorer")


def margin_explorer(alpha: float = 10.0, d_x: float = 0.1, d_q: float = 0.05, d_max: float = 3.0) -> Explorer:
    """Sliders for ``alpha`` and the pair's pose distances ``d_x`` (m), ``d_q`` (quaternion distance) against the
    MDLoss hinge ``max(d_x + alpha d_q - d, 0)^2`` as a function of the feature distance ``d``
    (eq. e:metric_distance_loss)."""
    controls = {"alpha": _slider("α", alpha, 0, 500, 1.0), "d_x": _slider("d_x (m)", d_x, 0, 2, 0.01),
                "d_q": _slider("d_q", d_q, 0, 0.5, 0.005)}

    def render(alpha, d_x, d_q):
        m = d_x + alpha * d_q
        info = (f"adaptive margin m = d_x + α d_q = {d_x:.3f} + {alpha:g} × {d_q:.3f} = {m:.3f}\n"
                f"the loss is zero once the features are at least {m:.3f} apart; at d = 0 it is {m * m:.4f}")
        return plots.margin_figure(alpha, d_x, d_q, d_max=max(d_max, 1.2 * m)), info

    return _explorer(controls, render, "MDLoss margin explorer")


def _index_slider(n: int, value: int, name: str, label: str, empty_message: str) -> W.IntSlider:
    """A slider over ``range(n)`` starting at ``value``; clear errors for an empty range or a bad start."""
    if n == 0:
        raise ValueError(empty_message)
    if not 0 <= value < n:
        raise ValueError(f"{name} must be in [0, {n}), got {value}")
    return W.IntSlider(value=value, min=0, max=n - 1, description=label, continuous_update=False,
                       layout=W.Layout(width="420px"))


def pair_browser(pair_dataset, index: int = 0) -> Explorer:
    """A slider over a PairDataset's indices showing the current and reference images (:func:`plots.pair_grid`)
    and their relative pose (eq. e:rel_pos, e:rel_ort)."""
    controls = {"index": _index_slider(len(pair_dataset), index, "index", "pair", "pair_browser: the dataset is empty")}

    def render(index):
        item = pair_dataset[index]
        fig = plots.pair_grid(pair_dataset, indices=[index], title="current | reference")
        x_rel = torch.as_tensor(item["x_rel"]).double()
        q_rel = torch.as_tensor(item["q_rel"]).double()
        dist, angle = plots.relative_motion(item)
        info = (f"pair {index}: current {int(item.get('index', index))}, reference {int(item.get('ref_index', -1))}\n"
                f"x_rel = x - x_ref = ({', '.join(f'{v:+.3f}' for v in x_rel.tolist())}) m, |x_rel| = {dist:.3f} m\n"
                f"q_rel = conj(q_ref) q = ({', '.join(f'{v:+.4f}' for v in q_rel.tolist())}), angle {angle:.2f}°")
        return fig, info

    return _explorer(controls, render, "Pair browser")


def trajectory_viewer(pred: Mapping, frame: int = 0, dims=None) -> Explorer:
    """A slider over the frames of a prediction dict (:func:`rgsiam.evaluate.predict`) showing the top-down
    trajectory (:func:`plots.trajectory_topdown`) with the selected frame and its errors."""
    if not isinstance(pred, Mapping) or "x_pred" not in pred or "x" not in pred:
        raise ValueError("trajectory_viewer needs a prediction dict from evaluate.predict (x_pred, q_pred, x, q)")
    controls = {"frame": _index_slider(len(pred["x"]), frame, "frame", "frame", "trajectory_viewer: no frames")}

    def render(frame):
        fig = plots.trajectory_topdown(pred, dims=dims, highlight=frame)
        x, xp = torch.as_tensor(pred["x"][frame]), torch.as_tensor(pred["x_pred"][frame])
        info = (f"frame {frame}: ground truth ({', '.join(f'{v:+.3f}' for v in x.tolist())}) m, "
                f"predicted ({', '.join(f'{v:+.3f}' for v in xp.tolist())}) m\n" + fig.axes[0].texts[-1].get_text())
        return fig, info

    return _explorer(controls, render, "Trajectory viewer")
