"""Loader edges (from a mutation review): Cambridge normalises a nearly unit WPQR and refuses a short one, keeps a
row exactly at max_position; items are floats in [0, 1], and negative indices count from the end, for a
loader and for its pairs."""
import numpy as np
import pytest
import torch
from PIL import Image
from scipy.spatial.transform import Rotation

from rgsiam.data import Cambridge, PairDataset, SevenScenes

HEADER = "Visual Landmark Dataset V1\nImageFile, Camera Position [X Y Z W P Q R]\n\n"


def _cambridge(tmp_path, rows):
    scene = tmp_path / "ShopFacade"
    for rel, *_ in rows:
        (scene / rel).parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(np.zeros((6, 10, 3), np.uint8)).save(scene / rel)
    (scene / "dataset_train.txt").write_text(
        HEADER + "".join(f"{rel} " + " ".join(f"{v:.9f}" for v in vals) + "\n" for rel, vals in rows))
    return tmp_path


def test_cambridge_normalises_a_nearly_unit_wpqr(tmp_path):
    wpqr = Rotation.from_euler("zyx", [30, 10, -5], degrees=True).as_quat()[[3, 0, 1, 2]]
    wpqr = wpqr * np.sign(wpqr[0])
    root = _cambridge(tmp_path, [("seq1/frame00001.png", [1.0, 2.0, 3.0, *(1.008 * wpqr)])])  # |WPQR| = 1.008
    ds = Cambridge(root, "ShopFacade", "train")
    assert ds.q[0].norm().item() == pytest.approx(1.0, abs=1e-6)
    assert np.allclose(ds.q[0].numpy(), wpqr * [1, -1, -1, -1], atol=1e-6)  # conj(WPQR), unit


def test_cambridge_refuses_a_wpqr_much_shorter_than_unit(tmp_path):
    root = _cambridge(tmp_path, [("seq1/frame00001.png", [1.0, 2.0, 3.0, 0.5, 0.0, 0.0, 0.0])])  # norm 0.5
    with pytest.raises(ValueError, match="line 4: .*unit quaternion"):
        Cambridge(root, "ShopFacade", "train")


def test_cambridge_max_position_keeps_a_row_exactly_at_the_limit(tmp_path):
    root = _cambridge(tmp_path, [("seq1/frame00001.png", [3.0, 4.0, 0.0, 1, 0, 0, 0]),   # |XYZ| = 5 exactly
                                 ("seq1/frame00002.png", [6.0, 8.0, 0.0, 1, 0, 0, 0])])  # 10: dropped
    assert Cambridge(root, "ShopFacade", "train", max_position=5.0).paths == ["seq1/frame00001.png"]


@pytest.fixture
def chess(tmp_path):
    """<tmp>/chess/seq-01 with 3 frames: black, white, and a 0/255 checker; train = sequence1."""
    d = tmp_path / "chess" / "seq-01"
    d.mkdir(parents=True)
    imgs = [np.zeros((6, 8, 3), np.uint8), np.full((6, 8, 3), 255, np.uint8),
            (np.indices((6, 8)).sum(0) % 2 * 255).astype(np.uint8)[..., None].repeat(3, 2)]
    for f, img in enumerate(imgs):
        Image.fromarray(img).save(d / f"frame-{f:06d}.color.png")
        M = np.eye(4)
        M[:3, 3] = [f, 0, 0]
        (d / f"frame-{f:06d}.pose.txt").write_text("".join("\t".join(f"{v:.7e}" for v in r) + "\n" for r in M))
    (tmp_path / "chess" / "TrainSplit.txt").write_text("sequence1\n")
    return tmp_path


@pytest.mark.filterwarnings("ignore:7-Scenes chess/train")  # three frames, not the official 4000
def test_images_are_floats_in_0_1_with_white_at_exactly_1(chess):
    ds = SevenScenes(chess, "chess", "train")
    assert ds[0]["image"].max().item() == 0.0 and ds[1]["image"].min().item() == 1.0
    assert set(ds[2]["image"].unique().tolist()) == {0.0, 1.0}


@pytest.mark.filterwarnings("ignore:7-Scenes chess/train")  # three frames, not the official 4000
def test_negative_indices_count_from_the_end(chess):
    ds = SevenScenes(chess, "chess", "train")
    a, b = ds[-1], ds[len(ds) - 1]
    assert a["index"] == b["index"] == 2 and a["path"] == b["path"] and torch.equal(a["image"], b["image"])
    with pytest.raises(IndexError):
        ds[-4]


class _Base:
    def __init__(self, n=5):
        self.seq, self.frame = [1] * n, list(range(n))
        self.x, self.q = torch.randn(n, 3), torch.tensor([[1.0, 0, 0, 0]]).repeat(n, 1)

    def __len__(self):
        return len(self.seq)

    def __getitem__(self, i):
        i = i % len(self)  # as PoseDataset: negative indices count from the end
        return dict(image=torch.zeros(3, 4, 4), x=self.x[i], q=self.q[i], seq=self.seq[i], frame=self.frame[i], index=i)


def test_a_negative_index_is_the_frame_counted_from_the_end():
    pairs = PairDataset(_Base(), "next")
    last, neg = pairs[len(pairs) - 1], pairs[-1]
    assert neg["index"] == last["index"] == len(pairs) - 1
    assert neg["ref_index"] == last["ref_index"] == 3


@pytest.mark.filterwarnings("ignore:7-Scenes chess/train")  # three frames, not the official 4000
def test_the_first_frame_counted_from_the_end_is_in_range_and_len_is_not(chess):
    ds = SevenScenes(chess, "chess", "train")
    assert ds[-3]["index"] == 0 and ds[-3]["path"] == ds[0]["path"]
    with pytest.raises(IndexError, match="index 3 out of range for 3 frames"):
        ds[3]


@pytest.mark.filterwarnings("ignore:7-Scenes chess/train")  # three frames, not the official 4000
def test_a_cache_size_rounds_the_longer_side_and_the_pixel_values(chess):
    # 6 x 8 to a shorter side of 5: 5 x round(6.67) = 7; the resized white frame stays exactly white (the
    # interpolation gives 254.99998 in places, which a cast without rounding makes 254)
    ds = SevenScenes(chess, "chess", "train", cache=5)
    white, black = ds[1]["image"], ds[0]["image"]
    assert white.shape == (3, 5, 7) and white.min().item() == 1.0 and black.max().item() == 0.0


def test_grey_and_rgba_images_are_read_as_rgb_and_a_truncated_one_is_named(tmp_path):
    from rgsiam.data.base import read_image

    grey = (20 * np.arange(12)).astype(np.uint8).reshape(3, 4)
    Image.fromarray(grey, "L").save(tmp_path / "grey.png")
    rgba = np.zeros((3, 4, 4), np.uint8)
    rgba[..., 0], rgba[..., 3] = 200, 255
    Image.fromarray(rgba, "RGBA").save(tmp_path / "rgba.png")
    g, a = read_image(tmp_path / "grey.png"), read_image(tmp_path / "rgba.png")
    assert g.shape == a.shape == (3, 3, 4) and all(torch.equal(g[c], torch.from_numpy(grey)) for c in range(3))
    assert (a[0] == 200).all() and (a[1:] == 0).all()
    Image.fromarray(np.random.RandomState(0).randint(0, 256, (40, 40, 3), dtype=np.uint8)).save(tmp_path / "full.png")
    data = (tmp_path / "full.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(data[:len(data) // 2])  # PIL: OSError "image file is truncated"
    with pytest.raises(ValueError, match="cut.png cannot be decoded"):
        read_image(tmp_path / "cut.png")
