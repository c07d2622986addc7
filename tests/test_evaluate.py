"""Tests of rgsiam.evaluate: single-stream predictions, summaries, NaN handling, tables, the paper's numbers."""

import math
import re
from collections import namedtuple

import numpy as np
import pytest
import torch
from torch import nn
from torch.utils.data import Dataset

from rgsiam import evaluate as ev
from rgsiam.geometry import axis_angle_to_quat

FakePose = namedtuple("FakePose", "x q feat")


class FakeScene(Dataset):
    """Items like SevenScenes': the pose is written into the image so that FakeNet can read it back."""

    def __init__(self, n=10, seed=0, pairs=False):
        g = torch.Generator().manual_seed(seed)
        self.x = torch.randn(n, 3, generator=g)
        q = torch.randn(n, 4, generator=g)
        self.q = q / q.norm(dim=-1, keepdim=True) * torch.sign(q[:, :1])
        self.pairs = pairs

    def __len__(self):
        return len(self.x)

    def __getitem__(self, i):
        img = torch.zeros(3, 4, 4)
        img[0, 0, :3], img[1, 0, :4] = self.x[i], self.q[i]
        item = dict(image=img, x=self.x[i], q=self.q[i], seq=1, frame=i, path=f"f{i}.png", index=i)
        if self.pairs:
            item.update(image_ref=torch.ones(3, 4, 4), x_ref=self.x[0], q_ref=self.q[0])
        return item


class FakeNet(nn.Module):
    """Reads the pose from the image; ``q`` is returned unnormalised (x3), ``nan_at`` poisons one frame."""

    def __init__(self, nan_at=None, offset=0.0):
        super().__init__()
        self.w = nn.Parameter(torch.ones(1))
        self.nan_at, self.offset, self.calls = nan_at, offset, []

    def forward(self, img):
        self.calls.append((self.training, torch.is_grad_enabled(), img.shape[0]))
        x = img[:, 0, 0, :3] * self.w + self.offset
        q = img[:, 1, 0, :4] * 3.0
        if self.nan_at is not None:
            x = x.clone()
            x[img[:, 0, 0, 0] == self.nan_at] = float("nan")
        return FakePose(x, q, img.flatten(1))


def test_predict_single_stream_eval_mode_and_restores_training():
    ds, net = FakeScene(10), FakeNet()
    net.train()
    pred = ev.predict(net, ds, batch_size=4)
    assert net.training  # restored
    assert [c[2] for c in net.calls] == [4, 4, 2]
    assert all(not training and not grad for training, grad, _ in net.calls)
    assert pred["x_pred"].shape == (10, 3) and pred["q_pred"].shape == (10, 4)
    assert torch.allclose(pred["q_pred"].norm(dim=-1), torch.ones(10))
    assert torch.equal(pred["index"], torch.arange(10)) and torch.equal(pred["frame"], torch.arange(10))
    assert torch.allclose(pred["x"], ds.x) and torch.allclose(pred["q"], ds.q)


def test_predict_gives_every_submodule_its_own_mode_back():
    ds, net = FakeScene(4), FakeNet()
    net.frozen = nn.BatchNorm1d(2)  # a frozen stem's BatchNorm: eval mode inside a training model
    net.train()
    net.frozen.eval()
    ev.predict(net, ds)
    assert net.training and not net.frozen.training  # model.train(True) would have woken it up


def test_predict_batching_invariant_and_pair_dataset():
    a = ev.predict(FakeNet(offset=0.1), FakeScene(7), batch_size=1)
    b = ev.predict(FakeNet(offset=0.1), FakeScene(7, pairs=True), batch_size=64, progress=True)
    for k in ("x_pred", "q_pred", "x", "q"):
        assert torch.allclose(a[k], b[k])


@pytest.mark.parametrize("wrap", [lambda o: {"x": o.x, "q": o.q, "feat": o.feat}, lambda o: (o.x, o.q, o.feat),
                                  lambda o: [o.x, o.q]])
def test_predict_reads_a_pose_from_a_dict_or_a_tuple_output(wrap):
    class Wrapped(FakeNet):
        def forward(self, img):
            return wrap(super().forward(img))

    a = ev.predict(FakeNet(offset=0.1), FakeScene(5))
    b = ev.predict(Wrapped(offset=0.1), FakeScene(5))
    assert all(torch.equal(a[k], b[k]) for k in ("x_pred", "q_pred"))


def test_predict_refuses_an_output_without_a_pose():
    class Bad(FakeNet):
        def forward(self, img):
            return super().forward(img).x  # one tensor: no (x, q)

    with pytest.raises(ValueError, match="cannot read a pose \\(x, q\\) from a model output of type Tensor"):
        ev.predict(Bad(), FakeScene(3))


def test_evaluate_perfect_and_offset_model():
    res = ev.evaluate(FakeNet(), FakeScene(9))
    assert res["median_pos"] < 1e-6 and res["median_rot"] < 0.05 and res["n"] == 9 and res["n_nan"] == 0
    assert res["within"] == {"0.25m/2deg": 1.0, "0.5m/5deg": 1.0, "5m/10deg": 1.0}
    res = ev.evaluate(FakeNet(offset=1.0), FakeScene(9), batch_size=2)  # every frame off by sqrt(3) m
    assert res["median_pos"] == pytest.approx(math.sqrt(3), rel=1e-5)
    assert res["within"]["0.5m/5deg"] == 0.0 and res["within"]["5m/10deg"] == 1.0
    assert res["pos"].shape == (9,) and "pred" in res


def test_rotation_error_has_the_factor_two():
    q = torch.tensor([[1.0, 0, 0, 0]]).repeat(3, 1)
    q_pred = axis_angle_to_quat(torch.tensor([[0, 0, math.radians(10.0)]] * 3))
    err = ev.pose_errors(dict(x_pred=torch.zeros(3, 3), q_pred=q_pred, x=torch.zeros(3, 3), q=q))
    assert torch.allclose(err["rot"], torch.full((3,), 10.0), atol=1e-3)


def test_summarize_known_values_and_thresholds():
    s = ev.summarize(torch.tensor([0.1, 0.3, 0.6, 6.0]), torch.tensor([1.0, 3.0, 4.0, 20.0]))
    assert s["median_pos"] == pytest.approx(0.45) and s["median_rot"] == pytest.approx(3.5)
    assert s["mean_pos"] == pytest.approx(1.75) and s["mean_rot"] == pytest.approx(7.0)
    assert s["within"] == {"0.25m/2deg": 0.25, "0.5m/5deg": 0.5, "5m/10deg": 0.75}
    s = ev.summarize([0.1, 0.2], [1.0, 9.0], thresholds=[(1.0, 5.0)])
    assert s["within"] == {"1m/5deg": 0.5}
    # a frame exactly at a threshold counts as within it (pos <= d and rot <= a), one just beyond does not
    s = ev.summarize([0.25, 0.25, 0.2501], [2.0, 2.001, 2.0])
    assert s["within"]["0.25m/2deg"] == pytest.approx(1 / 3)


def test_nan_predictions_do_not_vanish():
    ds = FakeScene(5)
    net = FakeNet(nan_at=float(ds.x[2, 0]))
    with pytest.raises(ValueError, match="1 of 5 frames have NaN"):
        ev.evaluate(net, ds)
    res = ev.evaluate(net, ds, nan="inf")
    assert res["n_nan"] == 1 and res["n"] == 5 and res["within"]["5m/10deg"] == pytest.approx(0.8)
    assert math.isinf(res["mean_pos"])
    # NaN counts as a failure inside the median: 3 of 4 frames infinitely wrong -> median inf
    s = ev.summarize([0.1, float("nan"), float("nan"), float("nan")], [1.0, 1.0, 1.0, 1.0], nan="inf")
    assert math.isinf(s["median_pos"])
    # a zero quaternion has no orientation: NaN error, caught too
    err = ev.pose_errors(dict(x_pred=torch.zeros(2, 3), q_pred=torch.zeros(2, 4), x=torch.zeros(2, 3),
                              q=torch.tensor([[1.0, 0, 0, 0]] * 2)))
    with pytest.raises(ValueError, match="2 of 2 frames have NaN"):
        ev.summarize(err["pos"], err["rot"])


def test_bad_inputs():
    with pytest.raises(ValueError, match="dataset is empty"):
        ev.predict(FakeNet(), FakeScene(0))
    with pytest.raises(ValueError, match="batch_size must be >= 1, got 0"):
        ev.predict(FakeNet(), FakeScene(2), batch_size=0)
    with pytest.raises(ValueError, match="same number of frames, got 2 and 1"):
        ev.summarize([0.1, 0.2], [1.0])
    with pytest.raises(ValueError, match="no frames"):
        ev.summarize([], [])
    with pytest.raises(ValueError, match="nan must be 'raise' or 'inf', got 'omit'"):
        ev.summarize([0.1], [1.0], nan="omit")
    with pytest.raises(ValueError, match=r"lacks \['q_pred', 'x', 'q'\]"):
        ev.pose_errors({"x_pred": torch.zeros(1, 3)})


def test_formats():
    assert ev.format_pair(0.099, 5.19) == "0.099m, 5.19°"
    assert ev.format_pair(0.26, None) == "0.260m, N/A"
    assert ev.format_mean_std([0.095, 0.103], [5.05, 5.33]) == "0.099±0.006m, 5.19±0.20°"
    assert ev.format_mean_std([0.1], [5.0]) == "0.100±0.000m, 5.00±0.00°"


def test_results_table_average_is_mean_of_medians_and_markdown():
    rows = {"Chess": {"G": (0.135, 7.62), "Ours": (0.099, 5.19)},
            "Fire": {"G": (0.285, 13.13), "Ours": {"median_pos": 0.253, "median_rot": 11.63}}}
    t = ev.results_table(rows)
    assert t[0] == ["Scene", "G", "Ours"]
    assert t[-1] == ["Average", "0.210m, 10.38°", "0.176m, 8.41°"]
    md = ev.to_markdown(t)
    assert md.splitlines()[0] == "| Scene | G | Ours |" and "| Chess | 0.135m, 7.62° | 0.099m, 5.19° |" in md
    assert ev.to_markdown(t[1:], header=t[0]) == md
    t = ev.results_table({"Chess": {"A": (0.1, 5.0)}, "Fire": {}})
    assert t[2] == ["Fire", "—"] and t[3] == ["Average", "—"]
    seeds = {"Chess": {"A": ([0.1, 0.2], [4.0, 6.0])}, "Fire": {"A": ([0.3, 0.4], [6.0, 8.0])}}
    assert ev.results_table(seeds)[-1] == ["Average", "0.250±0.071m, 6.00±1.41°"]
    with pytest.raises(ValueError):
        ev.to_markdown([["a", "b"], ["only one"]])
    with pytest.raises(ValueError):
        ev.results_table({"Chess": {"A": 0.1}})
    with pytest.raises(ValueError):
        ev.results_table({})


# Rows copied verbatim from the paper's LaTeX (paper/000_f506f80eb3f51b2f.txt)
LATEX_ROWS = {
    ("tab:comparison_7Scenes", "Ours"): r"""Chess & 0.32m,~$8.12^\circ$ & 0.37m,~$7.24^\circ$ &0.24m,~$5.77^\circ$ &0.18m,~N/A& 0.15m,~ $6.53^\circ$ & 0.13m,~$\textbf{4.48}^\circ$ &0.13m,~ $6.46^\circ$ & \textbf{0.099}m,~$5.19^\circ$""",
    ("tab:loss analysis:7Scene", "G+C"): r"""Stairs & 0.345m,~$13.51^\circ$ & 0.324m,~$\textbf{12.07}^\circ$ &0.279m,~$13.18^\circ$  &\textbf{0.260}m,~~$13.13^\circ$""",
    ("tab:rel_loss analysis:Cam", "G+M"): r"""Average& 1.396m,~~~$4.97^\circ$ &1.275m,~~~$4.257^\circ$ & 1.308m,~~~$4.09^\circ$ &1.282m,~~~$4.06^\circ$ &\textbf{1.242}m,~~~ $\textbf{3.23}^\circ$""",
    ("tab:refence performance:Cam", "Random"): r"""ShopFacade      &0.858m,~$5.92^\circ$ & 1.000m,~$\textbf{4.91}^\circ$ &\textbf{0.834}m,~$5.56^\circ$""",
}


def _parse_latex_row(row):
    cells = [c.strip() for c in row.split("&")]
    out = []
    for c in cells[1:]:
        c = re.sub(r"\\textbf\{([^}]*)\}", r"\1", c)
        m = re.match(r"([\d.]+)m,[~\s$]*([\d.]+|N/A)", c)
        out.append((float(m.group(1)), None if m.group(2) == "N/A" else float(m.group(2))))
    return cells[0], out


@pytest.mark.parametrize("key", list(LATEX_ROWS))
def test_paper_results_match_latex_rows(key):
    table, column = key
    scene, cells = _parse_latex_row(LATEX_ROWS[key])
    columns = list(ev.PAPER_RESULTS[table])
    assert [ev.PAPER_RESULTS[table][c][scene] for c in columns] == cells
    assert column in columns


def _decimals(v: float) -> int:
    text = repr(float(v))
    return len(text.split(".")[1]) if not text.endswith(".0") else 0


def test_paper_averages_are_means_of_scenes_where_consistent():
    checked = 0
    for table, cols in ev.PAPER_RESULTS.items():
        if table == "tab:dataset_details":
            continue
        for col, d in cols.items():
            scenes = [v for k, v in d.items() if k != "Average"]
            for j, name in ((0, "pos"), (1, "rot")):
                if d["Average"][j] is None:
                    continue
                # printed decimals (10.4 -> 1; a float drops trailing zeros, so the scenes take their longest):
                # the mean of rounded scenes is off by at most half their last digit, the Average by half its own
                avg_digits = _decimals(d["Average"][j])
                scene_digits = max(_decimals(v[j]) for v in scenes)
                tol = 0.5 * 10 ** -avg_digits + 0.5 * 10 ** -scene_digits
                gap = abs(sum(v[j] for v in scenes) / len(scenes) - d["Average"][j])
                if (table, col, name) in ev.PAPER_INCONSISTENCIES:
                    assert gap > tol  # the list names real inconsistencies only
                else:
                    assert gap <= tol, (table, col, name)
                    checked += 1
    assert checked >= 60


def test_paper_tables_shapes_and_known_entries():
    P = ev.PAPER_RESULTS
    assert P["tab:comparison_7Scenes"]["Ours"]["Average"] == (0.177, 9.39)
    assert P["tab:comparison_Cambridge"]["Ours"]["StMarysChurch"] == (1.650, 2.98)
    assert P["tab:loss analysis:Cam"]["Ours"]["StMarysChurch"] == (1.615, 2.98)  # as printed
    assert P["tab:metric_loss analysis:7Scene"]["LossSiamese"]["Average"] == (0.201, 9.29)
    assert list(P["tab:refence performance:7scene"]) == ["G+R+C", "Random", "Next"]
    d = P["tab:dataset_details"]
    assert d["Next"]["Chess"] == 0.0700 and d["Random"]["StMarysChurch"] == 0.6471
    assert d["Spatial scope(m)"]["KingsCollege"] == (140, 40)
    cam = {"KingsCollege": (1220, 343), "OldHospital": (895, 182), "ShopFacade": (231, 103),
           "StMarysChurch": (1487, 530)}
    assert all((d["Training"][s], d["Testing"][s]) == v for s, v in cam.items())
    for table in P:
        if table.endswith("7Scene") or table.endswith("7Scenes") or table.endswith("7scene"):
            assert len(next(iter(P[table].values()))) == 8  # 7 scenes + Average
    assert ev.paper_result("tab:dataset_details", "Next", "red_kitchen") == 0.0749
    assert ev.paper_result("tab:loss analysis:7Scene", "G", "redkitchen") == (0.266, 8.21)
    with pytest.raises(ValueError):
        ev.paper_result("tab:nope", "G", "Chess")
    with pytest.raises(ValueError):
        ev.paper_result("tab:loss analysis:7Scene", "G", "Kitchen")


def test_paper_table_rows():
    t = ev.paper_table("tab:loss analysis:7Scene", columns=["G", "Ours"])
    assert t[0] == ["Scene", "G", "Ours"] and t[1] == ["Chess", "0.135m, 7.62°", "0.099m, 5.19°"]
    assert t[-1] == ["Average", "0.230m, 10.34°", "0.177m, 9.39°"]
    assert ev.paper_table("tab:comparison_7Scenes", ["Vidloc"])[1] == ["Chess", "0.180m, N/A"]
    with pytest.raises(ValueError):
        ev.paper_table("tab:dataset_details")


# ---------------------------------------------------------------------------------------------------------
# Against the real model and data
# ---------------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tiny_test_split():
    from rgsiam import data
    return data.SyntheticScene("indoor", "tiny").dataset("test", transform=data.small_transforms(32, train=False))


def test_evaluate_real_siamese_net_on_synthetic_scene(tiny_test_split):
    from rgsiam.data import PairDataset
    from rgsiam.model import SiameseNet

    torch.manual_seed(0)
    net = SiameseNet("compact").train()
    res = ev.evaluate(net, tiny_test_split, batch_size=16)
    assert net.training and res["n"] == len(tiny_test_split) and res["n_nan"] == 0
    from scipy.spatial.transform import Rotation

    # the medians against numpy and scipy on the predictions and the split's own labels (scipy's quaternions
    # are (x, y, z, w) and normalised on input; the angle of R_pred^-1 R is the rotation error)
    P = res["pred"]
    assert torch.equal(P["x"], tiny_test_split.x) and torch.equal(P["q"], tiny_test_split.q)
    x_pred, q_pred = P["x_pred"].double().numpy(), P["q_pred"].double().numpy()
    pos = np.linalg.norm(x_pred - tiny_test_split.x.double().numpy(), axis=1)
    wxyz = [1, 2, 3, 0]
    rel = Rotation.from_quat(q_pred[:, wxyz]).inv() * Rotation.from_quat(tiny_test_split.q.double().numpy()[:, wxyz])
    rot = np.degrees(rel.magnitude())
    assert res["median_pos"] == pytest.approx(float(np.median(pos)), rel=1e-5)
    assert res["median_rot"] == pytest.approx(float(np.median(rot)), rel=1e-4)
    for key, share in res["within"].items():  # both the position and the angle within the threshold
        m, d = (float(v) for v in re.findall(r"[\d.]+", key))
        assert share == pytest.approx(float(np.mean((pos <= m) & (rot <= d))), abs=1e-9), key
    # a PairDataset gives the same single-stream predictions (its reference images are ignored)
    pred = ev.predict(net, PairDataset(tiny_test_split, "next"), batch_size=64)
    assert torch.allclose(pred["x_pred"], res["pred"]["x_pred"], atol=1e-5)
    assert torch.equal(pred["seq"], torch.as_tensor(tiny_test_split.seq))


def test_mean_pose_baseline_by_hand():
    from types import SimpleNamespace

    from rgsiam.evaluate import mean_pose_baseline

    s = 2 ** -0.5
    train = SimpleNamespace(x=torch.tensor([[0.0, 0, 0], [2.0, 0, 0]]),
                            q=torch.tensor([[1.0, 0, 0, 0], [s, 0, 0, s]]))
    test = SimpleNamespace(x=torch.tensor([[1.0, 3.0, 0], [1.0, 0, 4.0], [1.0, 0, 0]]),
                           q=torch.tensor([[1.0, 0, 0, 0], [1.0, 0, 0, 0], [s, 0, 0, s]]))
    pos, rot = mean_pose_baseline(train, test)
    assert pos == pytest.approx(3.0)  # distances 3, 4, 0 from the mean (1, 0, 0)
    # the mean of identity and the 90-degree turn about z is the 45-degree turn: 45 degrees from each test frame
    assert rot == pytest.approx(45.0, abs=1e-4)


def test_mean_pose_baseline_across_w_zero_and_empty_parts():
    """Two turns of +-179 degrees about z are 2 degrees apart but lie on opposite sides of w = 0's cut: the
    stored-hemisphere mean lands 179 degrees from both, the convention-dependent bound the docstring states."""
    from types import SimpleNamespace

    from rgsiam.evaluate import mean_pose_baseline
    from rgsiam.geometry import axis_angle_to_quat, qhemisphere

    z = torch.tensor([0.0, 0.0, 1.0])
    q = qhemisphere(torch.stack([axis_angle_to_quat(z * math.radians(a)) for a in (179.0, -179.0)]))
    train = SimpleNamespace(x=torch.zeros(2, 3), q=q)
    assert mean_pose_baseline(train, train)[1] == pytest.approx(179.0, abs=1e-3)
    empty = SimpleNamespace(x=torch.zeros(0, 3), q=torch.zeros(0, 4))
    with pytest.raises(ValueError, match="0 test frames"):
        mean_pose_baseline(train, empty)


def _zq(deg):  # a rotation by deg about z, (4,)
    return axis_angle_to_quat(torch.tensor([[0.0, 0.0, math.radians(deg)]]))[0]


def test_mean_pose_baseline_rotation_is_a_median_not_a_mean():
    from types import SimpleNamespace

    train = SimpleNamespace(x=torch.zeros(2, 3), q=torch.stack([_zq(0), _zq(0)]))
    test = SimpleNamespace(x=torch.zeros(3, 3), q=torch.stack([_zq(10), _zq(20), _zq(90)]))
    assert ev.mean_pose_baseline(train, test)[1] == pytest.approx(20.0, abs=1e-3)  # errors 10, 20, 90; mean 40


def test_a_frame_with_a_nan_position_is_infinitely_wrong_in_rotation_too():
    s = ev.summarize([0.1, float("nan"), float("nan")], [1.0, 1.0, 1.0], nan="inf")
    assert s["n_nan"] == 2 and math.isinf(s["median_rot"]) and math.isinf(s["mean_rot"])


def test_the_average_row_is_the_mean_over_scenes_not_their_median():
    rows = {"A": {"c": (0.1, 1.0)}, "B": {"c": (0.2, 2.0)}, "C": {"c": (0.9, 9.0)}}
    assert ev.results_table(rows)[-1] == ["Average", "0.400m, 4.00°"]  # medians would give 0.200m, 2.00°
    seeds = {"A": {"c": ([0.1, 0.2], [1.0, 2.0])}, "B": {"c": ([0.2, 0.4], [2.0, 4.0])},
             "C": {"c": ([0.9, 1.2], [9.0, 12.0])}}
    # per seed: pos (0.4, 0.6) -> 0.500 ± 0.141; rot (4, 6) -> 5.00 ± 1.41
    assert ev.results_table(seeds)[-1] == ["Average", "0.500±0.141m, 5.00±1.41°"]


def test_mean_pose_baseline_takes_its_medians_as_summarize_does():
    """An even number of test frames: the median is the mean of the two middle errors (np.median), as a model's
    medians are (``summarize``), not the lower one that torch's ``median`` returns."""
    from types import SimpleNamespace

    train = SimpleNamespace(x=torch.zeros(2, 3), q=torch.stack([_zq(0), _zq(0)]))
    test = SimpleNamespace(x=torch.tensor([[1.0, 0, 0], [2.0, 0, 0], [3.0, 0, 0], [10.0, 0, 0]]),
                           q=torch.stack([_zq(10), _zq(20), _zq(30), _zq(100)]))
    pos, rot = ev.mean_pose_baseline(train, test)
    assert pos == pytest.approx(2.5) and rot == pytest.approx(25.0, abs=1e-3)
    s = ev.summarize([1.0, 2.0, 3.0, 10.0], [10.0, 20.0, 30.0, 100.0])
    assert (s["median_pos"], s["median_rot"]) == (pytest.approx(pos), pytest.approx(rot, abs=1e-3))


def test_mean_pose_baseline_refuses_an_empty_training_part():
    from types import SimpleNamespace

    empty = SimpleNamespace(x=torch.zeros(0, 3), q=torch.zeros(0, 4))
    test = SimpleNamespace(x=torch.zeros(2, 3), q=torch.tensor([[1.0, 0, 0, 0]] * 2))
    with pytest.raises(ValueError, match="got 0 training and 2 test frames"):
        ev.mean_pose_baseline(empty, test)


def test_evaluate_passes_its_thresholds_to_the_summary():
    res = ev.evaluate(FakeNet(offset=1.0), FakeScene(4), thresholds=[(2.0, 1.0), (1.0, 1.0)])  # sqrt(3) m off
    assert res["within"] == {"2m/1deg": 1.0, "1m/1deg": 0.0}


def test_an_average_over_a_missing_orientation_is_missing_and_mixed_seed_columns_are_refused():
    t = ev.results_table({"Chess": {"Vidloc": (0.18, None)}, "Fire": {"Vidloc": (0.26, 12.0)}})
    assert t[-1] == ["Average", "0.220m, N/A"]  # not the mean of the scenes that have one
    for fire in ((0.3, 6.0), ([0.3], [6.0])):  # a single value, or one seed beside two
        with pytest.raises(ValueError, match="cannot average a column"):
            ev.results_table({"Chess": {"A": ([0.1, 0.2], [4.0, 6.0])}, "Fire": {"A": fire}})


def test_markdown_aligns_the_scene_column_left_and_the_numbers_right():
    md = ev.to_markdown(ev.results_table({"Chess": {"G": (0.135, 7.62), "Ours": (0.099, 5.19)}}))
    assert md.splitlines()[1] == "|:---|---:|---:|"
