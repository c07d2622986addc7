"""Look-alike test frames (nearest training image by descriptor taken far away) and their medians, on hand-made
cases where the look-alikes are known."""

import math

import pytest
import torch

from rgsiam.evaluate import LOOKALIKE_THRESHOLDS, lookalike_evaluation, lookalike_frames, lookalike_summary
from rgsiam.geometry import axis_angle_to_quat
from rgsiam.gist import image_gist, nearest_neighbours


def _zq(deg):
    return axis_angle_to_quat(torch.tensor([[0.0, 0.0, math.radians(deg)]]))[0]


# four training frames: descriptors e0..e3, poses below
TRAIN_F = torch.eye(4)
TRAIN_X = torch.tensor([[0.0, 0, 0], [5.0, 0, 0], [0.9, 0, 0], [0.5, 0, 0]])
TRAIN_Q = torch.stack([_zq(0), _zq(0), _zq(0), _zq(90)])
# five test frames, each nearest (by descriptor) to the training frame named in the comment
TEST_F = torch.tensor([[0.9, 0.1, 0, 0],   # -> 0, 0.2 m, 0 deg away: not a look-alike
                       [0.1, 0.8, 0, 0],   # -> 1, 5 m away: look-alike (position)
                       [0, 0, 1.0, 0.2],   # -> 2, 0.9 m, 10 deg away: not (both within)
                       [0, 0, 0.1, 0.7],   # -> 3, 0.0 m but 90 deg away: look-alike (orientation)
                       [0.2, 0, 0, 0.1]])  # -> 0, 3 m away: look-alike
TEST_X = torch.tensor([[0.2, 0, 0], [0.0, 0, 0], [0.0, 0, 0], [0.5, 0, 0], [3.0, 0, 0]])
TEST_Q = torch.stack([_zq(0), _zq(0), _zq(10), _zq(0), _zq(0)])


def test_nearest_neighbours_by_hand():
    idx, dist = nearest_neighbours(TEST_F, TRAIN_F, chunk=2)
    assert idx.tolist() == [0, 1, 2, 3, 0]
    assert dist[0].item() == pytest.approx(math.sqrt(0.01 + 0.01), rel=1e-6)
    assert torch.equal(nearest_neighbours(TRAIN_F, TRAIN_F)[0], torch.arange(4))
    with pytest.raises(ValueError, match="differ in length"):
        nearest_neighbours(TEST_F, TRAIN_F[:, :3])
    with pytest.raises(ValueError, match="non-empty"):
        nearest_neighbours(torch.zeros(0, 4), TRAIN_F)


def test_lookalike_frames_by_hand():
    fr = lookalike_frames(TEST_F, TRAIN_F, TEST_X, TEST_Q, TRAIN_X, TRAIN_Q)  # indoor: 1 m / 45 deg
    assert fr["mask"].tolist() == [False, True, False, True, True]
    assert fr["nearest"].tolist() == [0, 1, 2, 3, 0]
    assert torch.allclose(fr["pos"], torch.tensor([0.2, 5.0, 0.9, 0.0, 3.0]))
    assert torch.allclose(fr["rot"], torch.tensor([0.0, 0.0, 10.0, 90.0, 0.0]), atol=1e-4)
    # a looser position threshold keeps only the orientation look-alike and the 5 m one
    loose = lookalike_frames(TEST_F, TRAIN_F, TEST_X, TEST_Q, TRAIN_X, TRAIN_Q, max_pos=4.0, max_rot=45.0)
    assert loose["mask"].tolist() == [False, True, False, True, False]
    with pytest.raises(ValueError, match=r"test_features must be \(5, D\)"):
        lookalike_frames(TEST_F[:3], TRAIN_F, TEST_X, TEST_Q, TRAIN_X, TRAIN_Q)


def test_lookalike_summary_medians():
    pos = torch.tensor([0.1, 2.0, 0.3, 4.0, 6.0])
    rot = torch.tensor([1.0, 30.0, 3.0, 50.0, 10.0])
    mask = torch.tensor([False, True, False, True, True])
    s = lookalike_summary(pos, rot, mask)
    assert s["all"]["median_pos"] == pytest.approx(2.0) and s["all"]["median_rot"] == pytest.approx(10.0)
    assert s["lookalike"]["median_pos"] == pytest.approx(4.0) and s["lookalike"]["median_rot"] == pytest.approx(30.0)
    assert s["n_lookalike"] == 3 and s["share"] == pytest.approx(0.6) and s["lookalike"]["n"] == 3
    none = lookalike_summary(pos, rot, torch.zeros(5, dtype=torch.bool))
    assert none["lookalike"] is None and none["n_lookalike"] == 0
    with pytest.raises(ValueError, match="bool tensor of 5 frames"):
        lookalike_summary(pos, rot, torch.ones(5))


class _Images:
    """A pose dataset of hand-made images: vertical or horizontal stripes, at given poses."""

    def __init__(self, kinds, x, q):
        self.kinds, self.x, self.q = kinds, x, q

    def __len__(self):
        return len(self.kinds)

    def image(self, i):
        g = torch.Generator().manual_seed(i)
        t = torch.arange(48.0)
        stripes = 0.5 + 0.4 * torch.sin(t / 2.0)
        img = stripes[None, :].expand(48, 48) if self.kinds[i] == "v" else stripes[:, None].expand(48, 48)
        return (img + 0.02 * torch.randn(48, 48, generator=g)).clamp(0, 1)[None].expand(3, 48, 48).clone()


def test_lookalike_evaluation_with_gist():
    # training: vertical stripes at the origin, horizontal stripes 3 m away; test: horizontal stripes at the
    # origin (its nearest training image by GIST is the one 3 m away: a look-alike), vertical at the origin
    q0 = _zq(0)[None]
    train = _Images(["v", "h"], torch.tensor([[0.0, 0, 0], [3.0, 0, 0]]), q0.repeat(2, 1))
    test = _Images(["h", "v", "v"], torch.tensor([[0.0, 0, 0], [0.1, 0, 0], [0.0, 0.5, 0]]), q0.repeat(3, 1))
    g_test, g_train = image_gist(test, batch_size=2, size=32), image_gist(train, batch_size=1, size=32)
    assert g_test.shape == (3, 512) and g_train.shape == (2, 512)
    pred = {"x": test.x, "q": test.q, "x_pred": test.x + torch.tensor([[0.5, 0, 0], [0.1, 0, 0], [0.2, 0, 0]]),
            "q_pred": q0.repeat(3, 1)}
    out = lookalike_evaluation(pred, train, test, kind="indoor", size=32)  # GIST computed inside
    assert torch.allclose(out["frames"]["distance"], nearest_neighbours(g_test, g_train)[1], atol=1e-4)
    assert out["frames"]["nearest"].tolist() == [1, 0, 0] and out["frames"]["mask"].tolist() == [True, False, False]
    assert out["lookalike"]["median_pos"] == pytest.approx(0.5) and out["all"]["median_pos"] == pytest.approx(0.2)
    # outdoors the 3 m look-alike is within 10 m: no look-alike
    outdoor = lookalike_evaluation(pred, train, test, kind="outdoor", features=(g_test, g_train))
    assert outdoor["lookalike"] is None and outdoor["frames"]["nearest"].tolist() == [1, 0, 0]
    # a feature tensor instead of GIST gives the same machinery
    feats = (torch.tensor([[0.0, 1], [1.0, 0], [1.0, 0]]), torch.tensor([[1.0, 0], [0.0, 1]]))
    assert lookalike_evaluation(pred, train, test, features=feats)["frames"]["mask"].tolist() == [True, False, False]
    with pytest.raises(ValueError, match="kind"):
        lookalike_evaluation(pred, train, test, kind="street")
    with pytest.raises(ValueError, match="same test dataset"):
        lookalike_evaluation(dict(pred, x=pred["x"][:2]), train, test, features=feats)
    assert LOOKALIKE_THRESHOLDS == {"indoor": (1.0, 45.0), "outdoor": (10.0, 45.0)}


def test_lookalike_frames_refuses_poses_that_are_not_one_row_per_frame():
    with pytest.raises(ValueError, match=r"train_x and train_q must be \(N, 3\) and \(N, 4\)"):
        lookalike_frames(TEST_F, TRAIN_F, TEST_X, TEST_Q, TRAIN_X, TRAIN_Q[:2])  # had raised an IndexError
    with pytest.raises(ValueError, match="train_x and train_q"):
        lookalike_frames(TEST_F, TRAIN_F, TEST_X, TEST_Q, TRAIN_X, torch.cat([TRAIN_Q, TRAIN_Q]))  # had paired wrongly
    with pytest.raises(ValueError, match="test_x and test_q"):
        lookalike_frames(TEST_F, TRAIN_F, TEST_X[:, :2], TEST_Q, TRAIN_X, TRAIN_Q)


def test_lookalike_evaluation_and_the_protocol_use_one_gist_size(monkeypatch):
    import rgsiam.gist as G
    from rgsiam import evaluate as E

    sizes = []
    monkeypatch.setattr(G, "image_gist", lambda ds, size=128, **k: sizes.append(size) or torch.eye(len(ds.x), 4))
    ds = type("DS", (), {"x": TRAIN_X, "q": TRAIN_Q})()
    E.lookalike_evaluation({"x": TRAIN_X, "q": TRAIN_Q, "x_pred": TRAIN_X, "q_pred": TRAIN_Q}, ds, ds)
    from rgsiam import evidence

    evidence.lookalike_mask("indoor", ds, ds, key=None)
    assert sizes == [E.LOOKALIKE_GIST_SIZE] * 4 and E.LOOKALIKE_GIST_SIZE == 64


def test_a_diverged_run_counts_its_nan_frames_as_failures():
    """fit evaluates with nan="inf"; the look-alike medians of such a run must not raise, and count the NaN frame
    as a failure (an infinite error), as summarize does."""
    q0 = _zq(0)[None]
    train = _Images(["v", "h"], torch.tensor([[0.0, 0, 0], [3.0, 0, 0]]), q0.repeat(2, 1))
    test = _Images(["h", "v", "v"], torch.tensor([[0.0, 0, 0], [0.1, 0, 0], [0.0, 0.5, 0]]), q0.repeat(3, 1))
    feats = (torch.tensor([[0.0, 1], [1.0, 0], [1.0, 0]]), torch.tensor([[1.0, 0], [0.0, 1]]))
    pred = {"x": test.x, "q": test.q, "x_pred": test.x + torch.tensor([[math.nan, 0, 0], [0.1, 0, 0], [0.2, 0, 0]]),
            "q_pred": q0.repeat(3, 1)}
    with pytest.raises(ValueError, match="NaN"):
        lookalike_evaluation(pred, train, test, features=feats)
    out = lookalike_evaluation(pred, train, test, features=feats, nan="inf")
    assert out["lookalike"]["median_pos"] == math.inf and out["all"]["median_pos"] == pytest.approx(0.2)
    pos = torch.tensor([math.nan, 0.1, 0.2])
    s = lookalike_summary(pos, torch.zeros(3), torch.tensor([True, False, False]), nan="inf")
    assert s["lookalike"]["median_pos"] == math.inf


def test_lookalike_kind_and_mask_memo():
    from rgsiam.config import Config
    from rgsiam.evidence import lookalike_kind, lookalike_mask

    assert lookalike_kind(Config.preset("tiny")) == "indoor"
    assert lookalike_kind(Config.preset("tiny", scene="outdoor")) == "outdoor"
    assert lookalike_kind(Config.preset("paper", data="7scenes", scene="chess")) == "indoor"
    assert lookalike_kind(Config.preset("paper", data="cambridge", scene="KingsCollege")) == "outdoor"
    q0 = _zq(0)[None]
    train = _Images(["v", "h"], torch.tensor([[0.0, 0, 0], [3.0, 0, 0]]), q0.repeat(2, 1))
    test = _Images(["h", "v"], torch.tensor([[0.0, 0, 0], [0.1, 0, 0]]), q0.repeat(2, 1))
    far = _Images(["v", "h"], torch.tensor([[0.0, 0, 0], [0.2, 0, 0]]), q0.repeat(2, 1))  # same sizes, no look-alike
    a = lookalike_mask("indoor", train, test, key=("test", "a"))
    b = lookalike_mask("indoor", far, test, key=("test", "b"))  # another key: not a's memo despite equal sizes
    assert a.tolist() == [True, False] and b.tolist() == [False, False]
    assert lookalike_mask("indoor", far, test, key=("test", "a")).tolist() == [True, False]  # the memo, by key
    assert lookalike_mask("indoor", far, test, key=None).tolist() == [False, False]


def _zq(deg):  # a rotation by deg about z, (4,)
    return axis_angle_to_quat(torch.tensor([[0.0, 0.0, math.radians(deg)]]))[0]


def test_a_lookalike_frame_lies_strictly_farther_than_the_threshold():
    fr = lookalike_frames(torch.eye(2), torch.eye(2), torch.tensor([[1.0, 0, 0], [1.5, 0, 0]]),
                             torch.stack([_zq(0), _zq(0)]), torch.zeros(2, 3), torch.stack([_zq(0), _zq(0)]))
    assert fr["pos"].tolist() == [1.0, 1.5] and fr["mask"].tolist() == [False, True]


def test_nearest_neighbours_compares_in_float64():
    # 0.001 and 0.0005 from the query: float32 rounds both training rows to the same distance
    query = torch.tensor([[1e4 + 0.001]], dtype=torch.float64)
    idx, dist = nearest_neighbours(query, torch.tensor([[1e4], [1e4 + 0.0015]], dtype=torch.float64))
    assert idx.tolist() == [1] and dist.item() == pytest.approx(0.0005, rel=1e-3)


def test_lookalike_summary_takes_its_thresholds_and_negative_thresholds_are_refused():
    pos, rot = torch.tensor([0.1, 2.0, 0.3, 4.0, 6.0]), torch.tensor([1.0, 30.0, 3.0, 50.0, 10.0])
    s = lookalike_summary(pos, rot, torch.tensor([False, True, False, True, True]), thresholds=[(3.0, 40.0)])
    assert s["all"]["within"] == {"3m/40deg": 0.6} and s["lookalike"]["within"] == {"3m/40deg": pytest.approx(1 / 3)}
    with pytest.raises(ValueError, match="max_pos and max_rot must be >= 0"):
        lookalike_frames(TEST_F, TRAIN_F, TEST_X, TEST_Q, TRAIN_X, TRAIN_Q, max_pos=-1.0)


def test_lookalike_evaluation_refuses_predictions_of_the_test_frames_in_another_order():
    q0 = _zq(0)[None]
    train = _Images(["v", "h"], torch.tensor([[0.0, 0, 0], [3.0, 0, 0]]), q0.repeat(2, 1))
    test = _Images(["h", "v", "v"], torch.tensor([[0.0, 0, 0], [0.1, 0, 0], [0.0, 0.5, 0]]), q0.repeat(3, 1))
    feats = (torch.tensor([[0.0, 1], [1.0, 0], [1.0, 0]]), torch.tensor([[1.0, 0], [0.0, 1]]))
    pred = {"x": test.x.flip(0), "q": test.q, "x_pred": test.x, "q_pred": test.q}  # the same shape, reversed
    with pytest.raises(ValueError, match="same test dataset"):
        lookalike_evaluation(pred, train, test, features=feats)
