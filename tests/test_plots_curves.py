"""Tests of rgsiam.plots.training_curves (one panel per unit: position, orientation, total and metric, learned
weights, test errors) and of where trajectory_topdown puts its legend (outside the data, so that it never covers
the highlighted prediction)."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from rgsiam import plots  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _full_history(n=20):
    parts = ("L_Gx", "L_Cx", "L_Rx", "L_Gq", "L_Cq", "L_Rq")
    steps = []
    for s in range(n):
        rec = {k: (i + 1) / (s + 1) for i, k in enumerate(parts)}
        rec.update(step=s, epoch=s // 5, total=5.0 / (s + 1), L_x=sum(rec[k] for k in parts[:3]),
                   L_q=sum(rec[k] for k in parts[3:]), L_metric=0.0 if s > 3 else 0.1, s_x=0.01 * s,
                   s_q=-3 + 0.01 * s, lr=1e-3)
        steps.append(rec)
    evals = [dict(epoch=e, step=5 * e, median_pos=1.0 / (e + 1), median_rot=10.0 / (e + 1)) for e in range(4)]
    return {"steps": steps, "evals": evals}


def _labels(ax):
    return [ln.get_label() for ln in ax.get_lines()]


def test_training_curves_split_by_unit_with_distinct_colours():
    fig = plots.training_curves(_full_history(), title="run")
    ax_pos, ax_ort, ax_tot, ax_s, ax_e = fig.axes[:5]
    assert _labels(ax_pos) == ["L_Gx", "L_Cx", "L_Rx", "L_x"]
    assert _labels(ax_ort) == ["L_Gq", "L_Cq", "L_Rq", "L_q"]
    assert set(_labels(ax_tot)) == {"total", "L_metric"}
    assert _labels(ax_s) == ["s_x", "s_q"]
    assert len(fig.axes) == 6  # the twin axis for the orientation error
    for ax in (ax_pos, ax_ort):
        colours = [ln.get_color() for ln in ax.get_lines()]
        assert len(set(colours)) == len(colours)  # every line of a panel its own colour
        assert ax.get_yscale() == "log"
        assert ax.get_legend() is not None
    # the same term has the same colour in the position and the orientation panel
    assert [ln.get_color() for ln in ax_pos.get_lines()] == [ln.get_color() for ln in ax_ort.get_lines()]
    assert ax_tot.get_yscale() == "symlog"  # the hinge loss sits at exactly 0
    assert max(len(ax.get_lines()) for ax in fig.axes) <= 4


def test_training_curves_tolerates_missing_data():
    fig = plots.training_curves({"steps": [{"step": 0, "total": -1.0}, {"step": 1}]})
    ax_pos, ax_ort, ax_tot, ax_s, ax_e = fig.axes
    assert ax_tot.get_yscale() == "symlog" and _labels(ax_tot) == ["total"]
    for ax in (ax_pos, ax_ort, ax_s, ax_e):
        assert ax.texts and ax.texts[0].get_text() == "no data"
    fig = plots.training_curves({})
    assert all(ax.texts and ax.texts[0].get_text() == "no data" for ax in fig.axes)
    fig = plots.training_curves({"evals": [{"epoch": 0, "median_pos": 0.5}]})
    assert len(fig.axes) == 5 and not fig.axes[4].texts  # position errors only: no twin axis, not "no data"
    fig = plots.training_curves({"evals": [{"epoch": 0, "median_rot": 5.0}]})
    assert len(fig.axes) == 6 and not fig.axes[4].texts  # orientation only: drawn on the twin axis
    with pytest.raises(ValueError):
        plots.training_curves([1, 2])


def test_trajectory_legend_and_frame_text_lie_outside_the_data():
    n = 30
    t = torch.linspace(0, 6.0, n)
    x = torch.stack([torch.cos(t) * 2, torch.sin(t), 0 * t], dim=1)
    x_pred = x + 0.3 * torch.randn(n, 3, generator=torch.Generator().manual_seed(0))
    q = torch.tensor([1.0, 0, 0, 0]).expand(n, 4)
    pred = {"x": x, "x_pred": x_pred, "q": q, "q_pred": q}
    for frame in (0, 7, n - 1):
        fig = plots.trajectory_topdown(pred, highlight=frame)
        fig.canvas.draw()
        ax = fig.axes[0]
        box = ax.get_window_extent()
        leg = ax.get_legend().get_window_extent()
        text = ax.texts[-1].get_window_extent()
        assert leg.x0 >= box.x1 and text.x0 >= box.x1  # right of the axes, never over a point
        assert leg.x1 <= fig.bbox.x1 + 1 and text.x1 <= fig.bbox.x1 + 1  # and still inside the figure
        assert ax.texts[-1].get_text().startswith(f"frame {frame}: ")
        plt.close(fig)


def test_training_curves_names_the_split_of_the_evaluations():
    h = _full_history()
    assert plots.training_curves(h).axes[4].get_title() == "test-split median errors (diagnostic)"
    h["evals"] = [dict(e, split="val") for e in h["evals"]]
    assert plots.training_curves(h).axes[4].get_title() == "validation median errors"


def test_an_evaluation_within_an_epoch_sits_at_its_fraction():
    # a run stopped by max_steps at step 7 of 3-step epochs: its last evaluation records 2 completed epochs
    evals = [dict(step=3, epoch=1, split="val", median_pos=1.0), dict(step=6, epoch=2, split="val", median_pos=0.9),
             dict(step=7, epoch=2, split="val", median_pos=1.2)]
    fig = plots.training_curves({"steps": [], "evals": evals})
    xs = list(fig.axes[4].get_lines()[0].get_xdata())
    assert xs == pytest.approx([1.0, 2.0, 7 / 3])  # not two points at epoch 2
    assert fig.axes[4].get_xlabel() == "epoch"


def test_training_curves_without_evaluations_or_with_one_step():
    fig = plots.training_curves({"steps": [dict(step=0, epoch=0, total=1.0, L_Gx=0.5, s_x=0.0)]})
    assert fig.axes[4].get_title() == "median errors (no evaluations)"  # not a "test-split" claim
    lines = fig.axes[0].get_lines() + fig.axes[3].get_lines()
    assert lines and all(ln.get_marker() == "." for ln in lines)  # one point is drawn, not an empty line
    many = plots.training_curves(_full_history())
    assert all(ln.get_marker() in ("None", None, "") for ln in many.axes[0].get_lines())


def test_an_infinite_validation_median_is_marked_not_dropped():
    evals = [dict(step=3 * e, epoch=e, split="val", median_pos=p, median_rot=r)
             for e, p, r in ((1, 1.0, 10.0), (2, float("inf"), 12.0), (3, 0.8, float("nan")))]
    fig = plots.training_curves({"steps": [], "evals": evals})
    ax_e, ax_r = fig.axes[4], fig.axes[5]
    marks = [ln for ax in (ax_e, ax_r) for ln in ax.get_lines() if ln.get_marker() == "^"]
    assert [list(ln.get_xdata()) for ln in marks] == [[2.0], [3.0]]  # epoch 2's position, epoch 3's orientation
    labels = [t.get_text() for t in ax_e.get_legend().get_texts()]
    assert "position median infinite (most frames failed)" in labels
    assert "orientation median infinite (most frames failed)" in labels
    clean = plots.training_curves(_full_history())
    assert not [ln for ax in clean.axes for ln in ax.get_lines() if ln.get_marker() == "^"]


def test_training_curves_draw_each_series_against_the_step():
    h = _full_history()
    fig = plots.training_curves(h)
    steps = [s["step"] for s in h["steps"]]
    for ln, k in zip(fig.axes[3].get_lines(), ("s_x", "s_q")):
        assert (ln.get_label(), list(ln.get_xdata()), list(ln.get_ydata())) == (k, steps, [s[k] for s in h["steps"]])
    gx = fig.axes[0].get_lines()[0]
    assert list(gx.get_xdata()) == steps and list(gx.get_ydata()) == [s["L_Gx"] for s in h["steps"]]
