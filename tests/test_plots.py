"""Tests of rgsiam.plots: every figure builds under Agg from small fakes and from tolerant inputs."""

import matplotlib

matplotlib.use("Agg")

import math  # noqa: E402

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from torch.utils.data import Dataset  # noqa: E402

from rgsiam import plots  # noqa: E402
from rgsiam.data.transforms import IMAGENET_MEAN, IMAGENET_STD  # noqa: E402
from rgsiam.geometry import axis_angle_to_quat, qconj, qmul  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def fake_pred(n=40, nan=False):
    t = torch.linspace(0, 2 * math.pi, n)
    x = torch.stack([torch.cos(t) * 2, torch.sin(t), 0.05 * t], dim=1)
    q = axis_angle_to_quat(torch.stack([0 * t, 0 * t, t], dim=1))
    x_pred = x + 0.1 * torch.randn(n, 3, generator=torch.Generator().manual_seed(0))
    q_pred = qmul(q, axis_angle_to_quat(torch.tensor([[0.0, 0.05, 0.0]]).expand(n, 3)))
    if nan:
        x_pred[3] = float("nan")
    return dict(x_pred=x_pred, q_pred=q_pred, x=x, q=q)


class FakePairs(Dataset):
    """PairDataset-like items: ImageNet-normalised images and the relative pose (eq. e:rel_pos, e:rel_ort)."""

    def __init__(self, n=5):
        self.n = n
        self.pred = fake_pred(n + 1)

    def __len__(self):
        return self.n

    def __getitem__(self, i):
        g = torch.Generator().manual_seed(i)
        img, img_ref = torch.rand(3, 24, 32, generator=g), torch.rand(3, 24, 32, generator=g)
        norm = lambda a: (a - torch.tensor(IMAGENET_MEAN)[:, None, None]) / torch.tensor(IMAGENET_STD)[:, None, None]  # noqa: E731
        x, q, xr, qr = self.pred["x"][i], self.pred["q"][i], self.pred["x"][i + 1], self.pred["q"][i + 1]
        return dict(image=norm(img), image_ref=norm(img_ref), x=x, q=q, x_ref=xr, q_ref=qr, x_rel=x - xr,
                    q_rel=qmul(qconj(qr), q), index=i, ref_index=i + 1)


def test_trajectories():
    pred = fake_pred()
    fig = plots.trajectory_3d(pred, max_lines=10)
    assert isinstance(fig, Figure) and fig.axes[0].name == "3d"
    assert len(fig.axes[0].lines) == 1 + 10
    fig = plots.trajectory_topdown(pred, highlight=5)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)"  # largest spread: x then y
    assert "frame 5:" in ax.texts[0].get_text() and "°" in ax.texts[0].get_text()
    fig = plots.trajectory_topdown(pred, dims=(0, 2), error_lines=False)
    assert fig.axes[0].get_ylabel() == "z (m)"
    with pytest.raises(ValueError):
        plots.trajectory_topdown(pred, dims=(0, 0))
    with pytest.raises(ValueError):
        plots.trajectory_topdown(pred, highlight=99)
    with pytest.raises(ValueError):
        plots.trajectory_3d({"x": torch.zeros(3, 3)})
    flat = dict(pred, x=pred["x"] * torch.tensor([4.0, 3.0, 0.1]), x_pred=pred["x_pred"] * torch.tensor([4.0, 3.0, 0.1]))
    ax3 = plots.trajectory_3d(flat).axes[0]
    ranges = np.array([np.ptp(ax3.get_xlim()), np.ptp(ax3.get_ylim()), np.ptp(ax3.get_zlim())])
    box = ax3.get_box_aspect()
    assert box / box[0] == pytest.approx(ranges / ranges[0], rel=1e-6)  # a metre is a metre on every axis
    assert ranges[2] < 0.2 * ranges[0]  # the flat trajectory stays flat


def test_trajectories_draw_one_ground_truth_line_per_sequence():
    pred = dict(fake_pred(20), seq=torch.tensor([3] * 10 + [6] * 10))
    figs = ((plots.trajectory_topdown(pred, error_lines=False), 0), (plots.trajectory_3d(pred, max_lines=4), 4))
    for fig, n_err in figs:
        gt = [ln for ln in fig.axes[0].lines if ln.get_color() == "tab:blue"]
        assert [len(ln.get_xdata()) for ln in gt] == [10, 10] and len(fig.axes[0].lines) == 2 + n_err
        assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()].count("ground truth") == 1
    one = plots.trajectory_topdown(fake_pred(), error_lines=False)  # no seq: one line
    assert len(one.axes[0].lines) == 1


def test_error_cdf_overlays_runs_and_keeps_nan_as_failure():
    a, b = fake_pred(), fake_pred(nan=True)
    from rgsiam.evaluate import pose_errors

    fig = plots.error_cdf({"A": pose_errors(a), "B (pred dict)": b}, max_pos=1.0)
    ax_p, ax_r = fig.axes
    assert len(ax_p.get_lines()) == 2 + 2  # two runs + two threshold guides
    ys = ax_p.get_lines()[1].get_ydata()
    assert ys.max() == pytest.approx(39 / 40)  # the NaN frame never counts as a success
    assert "A (median" in ax_p.get_legend().get_texts()[0].get_text()
    ends = [ln.get_xdata()[-1] for ln in ax_p.get_lines()[:2]]
    assert ends == pytest.approx([1.0, 1.0])  # both curves run on, flat, to the axis limit
    assert ax_p.get_lines()[0].get_ydata()[-1] == 1.0 and ys[-1] == pytest.approx(39 / 40)
    fig = plots.error_cdf(pose_errors(a), thresholds=None)  # a single run
    assert len(fig.axes[0].get_lines()) == 1
    with pytest.raises(ValueError, match="q_pred missing"):
        plots.error_cdf({k: v for k, v in a.items() if k != "q_pred"})
    with pytest.raises(ValueError):
        plots.error_cdf({})
    with pytest.raises(ValueError):
        plots.error_cdf({"bad": {"foo": 1}})


def test_unnormalize_and_pair_grid():
    img = torch.rand(3, 8, 8)
    norm = (img - torch.tensor(IMAGENET_MEAN)[:, None, None]) / torch.tensor(IMAGENET_STD)[:, None, None]
    assert np.allclose(plots.unnormalize(norm), img.permute(1, 2, 0).numpy(), atol=1e-6)
    assert np.allclose(plots.unnormalize(img), img.permute(1, 2, 0).numpy())  # already in [0, 1]
    assert plots.unnormalize(torch.rand(8, 8)).shape == (8, 8, 3)
    with pytest.raises(ValueError):
        plots.unnormalize(torch.rand(2, 8, 8))
    ds = FakePairs(5)
    fig = plots.pair_grid(ds, n=4, cols=2)
    titled = [ax.get_title() for ax in fig.axes if ax.get_title()]
    assert len(titled) == 4 and titled[0].startswith("0 -> 1:") and " m, " in titled[0] and titled[0].endswith("°")
    item = ds[0]
    d = float(item["x_rel"].norm())
    assert f"{d:.3f} m" in titled[0]
    fig = plots.pair_grid(ds, indices=[2])
    assert fig.axes[0].get_title().startswith("2 -> 3:")
    with pytest.raises(ValueError):
        plots.pair_grid(ds, indices=[7])


def test_average_error_bars():
    cfg = {"G": (0.23, 10.3), "G+C": ([0.2, 0.22], [9.9, 10.1]), "Ours": (0.18, 9.4)}
    fig = plots.average_error_bars(cfg, paper={"G": (0.230, 10.34), "Ours": (0.177, 9.39)})
    ax_p, ax_r = fig.axes
    assert len(ax_p.patches) == 6 and ax_p.get_legend() is not None
    heights = [p.get_height() for p in ax_p.patches[:3]]
    assert heights == pytest.approx([0.23, 0.21, 0.18])
    fig = plots.average_error_bars({"A": (1.0, 2.0)})
    assert len(fig.axes[0].patches) == 1
    with pytest.raises(ValueError):
        plots.average_error_bars({})
    with pytest.raises(ValueError):
        plots.average_error_bars({"A": 1.0})


def test_draw_camera_points_along_its_z_axis():
    fig = plt.figure()
    ax = fig.add_subplot(projection="3d")
    q = axis_angle_to_quat(torch.tensor([0.0, math.pi / 2, 0.0]))  # camera z -> world x
    arts = plots.draw_camera(ax, [1.0, 2.0, 3.0], q, scale=2.0)
    assert len(arts) == 4 + 1 + 1 + 3
    z_axis = arts[-1]  # blue line: the optical axis
    xs, ys, zs = z_axis.get_data_3d()
    assert np.allclose([xs[1] - xs[0], ys[1] - ys[0], zs[1] - zs[0]], [1.2, 0, 0], atol=1e-6)
    with pytest.raises(ValueError):
        plots.draw_camera(plt.subplots()[1], [0, 0, 0], q)
    with pytest.raises(ValueError):
        plots.draw_camera(ax, [0, 0], q)
    fig = plots.camera_figure(q, title="t")
    assert fig.axes[0].get_title() == "t"


def test_margin_figure():
    fig = plots.margin_figure(alpha=10.0, d_x=0.2, d_q=0.03)
    ax = fig.axes[0]
    d, y = ax.get_lines()[0].get_data()
    assert y[0] == pytest.approx(0.5**2) and y[-1] == 0.0
    assert "0.500" in ax.get_legend().get_texts()[0].get_text()
    with pytest.raises(ValueError):
        plots.margin_figure(alpha=-1)
    fig.canvas.draw()
    label = ax.xaxis.label.get_window_extent()
    assert label.y0 >= 0 and label.x0 >= 0  # inside the saved figure, subscript and all


def test_pair_grid_on_a_real_pair_dataset():
    from rgsiam import data
    base = data.SyntheticScene("indoor", "tiny").dataset("test", transform=data.small_transforms(32, train=False))
    pairs = data.PairDataset(base, "next")
    fig = plots.pair_grid(pairs, n=3)
    ax = next(a for a in fig.axes if a.get_title())
    shown = np.asarray(ax.get_images()[0].get_array())
    # the left half is the current image, un-normalised: the ImageNet normalisation undone by hand, in [0, 1]
    item = pairs[0]["image"].permute(1, 2, 0).numpy()
    assert item.min() < 0  # the item is normalised, so the comparison below tests the un-normalisation
    mean, std = np.array(data.IMAGENET_MEAN), np.array(data.IMAGENET_STD)
    want = np.clip(item * std + mean, 0, 1)
    assert shown.shape[-1] == 3 and 0 <= shown.min() and shown.max() <= 1
    assert np.allclose(shown[:, :want.shape[1]], want, atol=1e-6)
    assert ax.get_title().startswith("0 -> 1:")


def test_trajectory_details_a_reader_relies_on():
    """One ground-truth legend entry without ``seq`` too, finite 3-D limits despite a failed (NaN) prediction, the
    highlighted frame's own errors, and a highlight just past the end refused by name."""
    pred = fake_pred()
    one = plots.trajectory_topdown(pred, error_lines=False).axes[0]
    assert [t.get_text() for t in one.get_legend().get_texts()] == ["ground truth", "predicted"]
    ax3 = plots.trajectory_3d(fake_pred(nan=True)).axes[0]
    assert np.isfinite([*ax3.get_xlim(), *ax3.get_ylim(), *ax3.get_zlim()]).all()
    text = plots.trajectory_topdown(pred, highlight=7).axes[0].texts[0].get_text()
    d = float((pred["x_pred"][7] - pred["x"][7]).norm())
    assert text == f"frame 7: {d:.3f} m, {math.degrees(0.05):.2f}°"
    with pytest.raises(ValueError, match="highlight"):
        plots.trajectory_topdown(pred, highlight=len(pred["x"]))


def test_error_cdf_guides_and_medians_are_those_of_their_panel():
    from rgsiam.geometry import position_error

    b = fake_pred(nan=True)
    ax_p, ax_r = plots.error_cdf({"B": b}).axes
    guides = lambda ax: sorted(ln.get_xdata()[0] for ln in ax.get_lines() if ln.get_linestyle() == ":")  # noqa: E731
    assert guides(ax_p) == [0.25, 0.5] and guides(ax_r) == [2.0, 5.0]  # (position m, orientation °) pairs
    pos = np.nan_to_num(plots.to_numpy(position_error(b["x_pred"], b["x"])), nan=np.inf)  # failed: infinite
    assert ax_p.get_legend().get_texts()[0].get_text() == f"B (median {np.median(pos):.3g})"


def test_pair_grid_spreads_its_pairs_and_gives_each_its_rotation_angle():
    ds = FakePairs(5)  # consecutive poses 72° apart about z
    titles = [ax.get_title() for ax in plots.pair_grid(ds, n=3).axes if ax.get_title()]
    assert [t.split(":")[0] for t in titles] == ["0 -> 1", "2 -> 3", "4 -> 5"]  # evenly spaced, ends included
    assert plots.relative_motion(ds[0])[1] == pytest.approx(72.0) and titles[0].endswith(", 72.0°")


def test_average_error_bars_orientation_panel_and_bar_positions():
    cfg = {"G": (0.23, 10.3), "G+C": ([0.2, 0.22], [9.9, 10.1]), "Ours": (0.18, 9.4)}
    ax_p, ax_r = plots.average_error_bars(cfg, paper={"G": (0.230, 10.34), "Ours": (0.177, 9.39)}).axes
    assert [p.get_height() for p in ax_r.patches[:3]] == pytest.approx([10.3, 10.0, 9.4])
    centres = [p.get_x() + p.get_width() / 2 for p in ax_p.patches]
    assert centres == pytest.approx([-0.2, 0.8, 1.8, 0.2, 1.2, 2.2])  # ours left of the paper's, side by side


def test_draw_camera_frustum_lies_ahead_of_the_camera_with_the_up_tick_above():
    fig = plt.figure()
    ax = fig.add_subplot(projection="3d")
    q = axis_angle_to_quat(torch.tensor([0.0, math.pi / 2, 0.0]))  # camera z -> world x, camera y (down) -> world y
    arts = plots.draw_camera(ax, [1.0, 2.0, 3.0], q, scale=2.0)
    corners = np.array([np.array(a.get_data_3d())[:, 1] for a in arts[:4]])  # far ends of the four edges
    assert np.allclose(corners.mean(axis=0), [3.0, 2.0, 3.0], atol=1e-6)  # centre + scale * optical axis
    apex = np.array(arts[5].get_data_3d())[:, 1]
    assert np.allclose(apex - (corners[0] + corners[1]) / 2, [0.0, -0.5, 0.0], atol=1e-6)  # up: camera -y
