"""7-Scenes and Cambridge loaders on fixtures written in the exact real formats, and every bad input."""

import math

import numpy as np
import pytest
import torch
from PIL import Image
from scipy.spatial.transform import Rotation

from rgsiam.data import Cambridge, SevenScenes
from rgsiam.data.sevenscenes import read_pose
from rgsiam.geometry import quat_to_matrix, rotation_error_deg


def _fmt(v):  # the real files: 9.9815768e-001
    m, e = f"{v:.7e}".split("e")
    return f"{m}e{int(e):+04d}"


def _png(path, seed, size=(8, 6)):
    rng = np.random.RandomState(seed)
    Image.fromarray(rng.randint(0, 256, (size[1], size[0], 3), dtype=np.uint8)).save(path)


def _pose_text(R, t):
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R, t
    return "".join("\t".join(_fmt(v) for v in row) + "\t\n" for row in M)


pytestmark = pytest.mark.filterwarnings("ignore:7-Scenes .* the official split has")


@pytest.fixture
def seven(tmp_path):
    """<tmp>/chess with seq-01 (3 frames), seq-02 (2 frames), seq-03 (2 frames); train 1,3 / test 2."""
    scene = tmp_path / "chess"
    rots = Rotation.random(7, random_state=0).as_matrix()
    k = 0
    for s, n in ((1, 3), (2, 2), (3, 2)):
        d = scene / f"seq-{s:02d}"
        d.mkdir(parents=True)
        for f in range(n):
            (d / f"frame-{f:06d}.pose.txt").write_text(_pose_text(rots[k], [0.1 * k, -0.2, 1.5 + k]))
            _png(d / f"frame-{f:06d}.color.png", k)
            k += 1
    (scene / "TrainSplit.txt").write_text("sequence1\n\n# a comment\nsequence3\n")
    (scene / "TestSplit.txt").write_text("sequence2\n")
    return tmp_path, rots


def test_sevenscenes_reads_real_format(seven):
    root, rots = seven
    assert "e-001\t" in (root / "chess/seq-01/frame-000000.pose.txt").read_text()
    tr, te = SevenScenes(root, "chess", "train"), SevenScenes(root, "chess", "test")
    assert len(tr) == 5 and len(te) == 2
    assert tr.paths[0] == "seq-01/frame-000000.color.png" and tr.seq == [1, 1, 1, 3, 3] and tr.frame == [0, 1, 2, 0, 1]
    assert tr.x.shape == (5, 3) and tr.q.shape == (5, 4) and (tr.q[:, 0] >= 0).all()
    assert torch.allclose(tr.x[3], torch.tensor([0.5, -0.2, 6.5]))
    ref = Rotation.from_matrix(rots[[0, 1, 2, 5, 6]]).as_quat()[:, [3, 0, 1, 2]]  # scipy is scalar-last
    ref = ref * np.sign(ref[:, :1])
    assert np.allclose(tr.q.numpy(), ref, atol=1e-6)
    item = tr[1]
    assert item["image"].shape == (3, 6, 8) and item["image"].dtype == torch.float32
    assert 0 <= item["image"].min() and item["image"].max() <= 1
    assert item["seq"] == 1 and item["frame"] == 1 and item["path"] == tr.paths[1] and item["index"] == 1


def test_sevenscenes_warns_when_a_known_scene_is_incomplete(seven):
    root, _ = seven
    with pytest.warns(UserWarning, match=r"chess/train: 5 frames, the official split has 4000"):
        SevenScenes(root, "chess", "train")
    (root / "chess").rename(root / "mychess")  # not one of the paper's scenes: no count to compare with
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert len(SevenScenes(root, "mychess", "train")) == 5


def test_sevenscenes_cache(seven):
    root, _ = seven
    ds = SevenScenes(root, "chess", "train", cache=True).preload()
    assert torch.equal(ds[0]["image"], SevenScenes(root, "chess", "train")[0]["image"])
    (root / "chess/seq-01/frame-000000.color.png").unlink()
    assert ds[0]["image"].shape == (3, 6, 8)  # served from memory
    small = SevenScenes(root, "chess", "train", cache=3)
    assert small[1]["image"].shape == (3, 3, 4)


def test_share_images_holds_one_decoded_copy(seven):
    """Two readings of one split (training and evaluation transforms) share the decoded images: an image decoded
    through either is in both, and each still applies its own transform. Other frames or cache settings are
    refused."""
    from rgsiam.data import small_transforms

    root, _ = seven
    a = SevenScenes(root, "chess", "train", transform=small_transforms(8, True, resize=9), cache=True)
    b = SevenScenes(root, "chess", "train", transform=small_transforms(8, False, resize=9), cache=True)
    assert b.share_images(a) is b and b._cache is a._cache
    b[2]
    assert set(a._cache) == {2} and torch.equal(a.raw(2), SevenScenes(root, "chess", "train").raw(2))
    assert a[2]["image"].shape == b[2]["image"].shape == (3, 8, 8)
    with pytest.raises(ValueError, match="cached alike"):
        SevenScenes(root, "chess", "train", cache=3).share_images(a)
    with pytest.raises(ValueError, match="same frames"):
        SevenScenes(root, "chess", "test", cache=True).share_images(a)


def test_bad_cache_settings(seven):
    root, _ = seven
    for bad in (0, -3, "yes", 2.5):
        with pytest.raises(ValueError, match="cache must be True, False or a positive"):
            SevenScenes(root, "chess", "train", cache=bad)
    with pytest.raises(ValueError, match=r"preload\(\) needs the dataset built with cache=True"):
        SevenScenes(root, "chess", "train").preload()


@pytest.mark.parametrize("case", ["root", "scene"])
def test_sevenscenes_missing_folders(seven, case):
    root, _ = seven
    args = (root / "nope", "chess") if case == "root" else (root, "kitchen")
    with pytest.raises(FileNotFoundError, match="README"):
        SevenScenes(*args, "train")


def test_sevenscenes_bad_splits(seven):
    root, _ = seven
    (root / "chess/TestSplit.txt").unlink()
    with pytest.raises(FileNotFoundError, match="TestSplit.txt"):
        SevenScenes(root, "chess", "test")
    (root / "chess/TestSplit.txt").write_text("sequence2\nseq 9\n")
    with pytest.raises(ValueError, match=r"TestSplit.txt, line 2"):
        SevenScenes(root, "chess", "test")
    (root / "chess/TestSplit.txt").write_text("sequence7\n")
    with pytest.raises(FileNotFoundError, match=r"line 1: sequence7"):
        SevenScenes(root, "chess", "test")
    (root / "chess/seq-07.zip").write_bytes(b"PK")
    with pytest.raises(FileNotFoundError, match=r"seq-07.zip is still zipped"):
        SevenScenes(root, "chess", "test")
    (root / "chess/seq-07").mkdir()
    with pytest.raises(ValueError, match="seq-07 holds no frame"):
        SevenScenes(root, "chess", "test")
    with pytest.raises(ValueError, match="split"):
        SevenScenes(root, "chess", "val")
    (root / "chess/TestSplit.txt").write_text("sequence2\n# again:\nSequence2\n")  # its frames would count twice
    with pytest.raises(ValueError, match=r"TestSplit.txt, line 3: sequence 2 is listed already \(line 1\)"):
        SevenScenes(root, "chess", "test")
    (root / "chess/TestSplit.txt").write_text("sequence2\nsequence3\n")  # 3 is a training sequence too
    for split in ("train", "test"):
        with pytest.raises(ValueError, match=r"both list sequence\(s\) 3: its frames would be trained on and tested"):
            SevenScenes(root, "chess", split)


@pytest.mark.parametrize("text,match", [
    ("1\t0\t0\t0\t\n0\t1\t0\t0\t\n0\t0\t1\t0\t\n", "4x4"),
    ("1\t0\t0\n0\t1\t0\t0\n0\t0\t1\t0\n0\t0\t0\t1\n", "line 1: expected 4 numbers"),
    ("1\t0\t0\t0\n0\tnan\t0\t0\n0\t0\t1\t0\n0\t0\t0\t1\n", "line 2: .*non-finite"),
    ("1\t0\t0\t0\n0\t1\t0\t0\n0\t0\tx1\t0\n0\t0\t0\t1\n", "line 3: cannot read"),
    ("1\t0\t0\t0\n0\t1.01\t0\t0\n0\t0\t1\t0\n0\t0\t0\t1\n", "not orthonormal"),
    ("-1\t0\t0\t0\n0\t1\t0\t0\n0\t0\t1\t0\n0\t0\t0\t1\n", "reflection"),
    ("1\t0\t0\t0\n0\t1\t0\t0\n0\t0\t1\t0\n0\t0\t1\t1\n", "line 4: last row of a rigid pose must be 0 0 0 1"),
])
def test_bad_pose_files(tmp_path, text, match):
    p = tmp_path / "frame-000000.pose.txt"
    p.write_text(text)
    with pytest.raises(ValueError, match=match) as e:
        read_pose(p)
    assert "frame-000000.pose.txt" in str(e.value)


def test_bad_pose_in_dataset_names_file(seven):
    root, _ = seven
    (root / "chess/seq-03/frame-000001.pose.txt").write_text("1 0 0 0\n0 1 0 0\n0 0 1 0\n")
    with pytest.raises(ValueError, match=r"seq-03.frame-000001.pose.txt"):
        SevenScenes(root, "chess", "train")


def test_missing_and_corrupt_images(seven):
    root, _ = seven
    ds = SevenScenes(root, "chess", "train")  # images are only read on access
    (root / "chess/seq-01/frame-000001.color.png").unlink()
    (root / "chess/seq-01/frame-000002.color.png").write_bytes(b"not a png")
    with pytest.raises(FileNotFoundError, match="frame-000001.color.png"):
        ds[1]
    with pytest.raises(ValueError, match="frame-000002.color.png"):
        ds[2]


HEADER = "Visual Landmark Dataset V1\nImageFile, Camera Position [X Y Z W P Q R]\n\n"


@pytest.fixture
def cambridge(tmp_path):
    scene = tmp_path / "ShopFacade"
    rows = []
    q = Rotation.random(5, random_state=1).as_quat()[:, [3, 0, 1, 2]]
    q[0] = -np.abs(q[0])  # a stored quaternion with w < 0: the loader flips it
    for k, (s, f) in enumerate([(2, 1), (2, 2), (3, 7), (1, 5), (1, 6)]):
        rel = f"seq{s}/frame{f:05d}.png"
        (scene / f"seq{s}").mkdir(parents=True, exist_ok=True)
        _png(scene / rel, k, (10, 6))
        rows.append(f"{rel} {10.0 * k:.6f} {-3.5:.6f} {1.7:.6f} " + " ".join(f"{v:.6f}" for v in q[k]))
    (scene / "dataset_train.txt").write_text(HEADER + "\n".join(rows[:3]) + "\n")
    (scene / "dataset_test.txt").write_text(HEADER + "\n".join(rows[3:]) + "\n")
    return tmp_path, q


def test_cambridge_reads_real_format(cambridge):
    root, q = cambridge
    tr, te = Cambridge(root, "ShopFacade", "train"), Cambridge(root, "ShopFacade", "test")
    assert len(tr) == 3 and len(te) == 2
    assert tr.paths == ["seq2/frame00001.png", "seq2/frame00002.png", "seq3/frame00007.png"]
    assert tr.seq == [2, 2, 3] and tr.frame == [1, 2, 7] and te.seq == [1, 1]
    assert torch.allclose(tr.x[:, 0], torch.tensor([0.0, 10.0, 20.0]))
    assert (tr.q[:, 0] >= 0).all() and torch.allclose(tr.q.norm(dim=1), torch.ones(3))
    # q = conj(WPQR) (the file is world-to-camera, rgsiam camera-to-world), then put on w >= 0
    conj = q * np.array([1.0, -1, -1, -1])
    assert np.allclose(tr.q[0].numpy(), -conj[0], atol=1e-5)  # stored w < 0: conjugated, then flipped
    assert np.allclose(tr.q[1].numpy(), conj[1] * np.sign(conj[1][0]), atol=1e-5)
    # the orientation error between two frames is the same in either convention (conjugating both labels)
    stored = Rotation.from_quat(q[:3][:, [1, 2, 3, 0]])
    angle = np.degrees((stored[[0, 0, 1]] * stored[[1, 2, 2]].inv()).magnitude())
    ours = rotation_error_deg(tr.q[[0, 0, 1]].double(), tr.q[[1, 2, 2]].double()).numpy()
    assert np.allclose(ours, angle, atol=1e-3)
    assert tr[2]["image"].shape == (3, 6, 10)
    # max_position drops rows whose |XYZ| is larger (absurd SfM positions); here |(20, -3.5, 1.7)| = 20.4
    near = Cambridge(root, "ShopFacade", "train", max_position=15)
    assert near.paths == tr.paths[:2] and torch.equal(near.x, tr.x[:2])


def test_cambridge_numbers_unnumbered_folders_alike_in_both_splits(cambridge):
    """Street-style folders (img_east, ...) get one number per folder, the same in train and test: their sorted
    order over both split files, after the numbered folders' largest number."""
    root, q = cambridge
    pose = " 1.0 2.0 3.0 " + " ".join(f"{v:.6f}" for v in q[0])
    (root / "ShopFacade/dataset_train.txt").write_text(
        HEADER + "".join(f"{d}/frame{k:05d}.png{pose}\n" for k, d in enumerate(["img_west", "img_east", "seq3"])))
    (root / "ShopFacade/dataset_test.txt").write_text(
        HEADER + "".join(f"{d}/frame{k:05d}.png{pose}\n" for k, d in enumerate(["img_south", "img_east"], 10)))
    tr, te = Cambridge(root, "ShopFacade", "train"), Cambridge(root, "ShopFacade", "test")
    # sorted: img_east 4, img_south 5, img_west 6 (seq3 keeps its 3)
    assert tr.seq == [6, 4, 3] and te.seq == [5, 4]


def test_cambridge_conjugates_a_hand_made_row_to_camera_to_world(cambridge):
    """A row written by hand in Cambridge's convention: XYZ the camera centre C, WPQR the world-to-camera rotation
    R_wc (x_cam = R_wc (X - C)). The loader must give the camera-to-world rotation R_wc^T (scipy's inverse)."""
    root, _ = cambridge
    r_wc = Rotation.from_euler("ZYX", [120.0, -20.0, 8.0], degrees=True)
    wpqr = r_wc.as_quat()[[3, 0, 1, 2]]  # scipy is scalar-last
    wpqr = wpqr * np.sign(wpqr[0])
    C = np.array([12.5, -3.25, 1.75])
    (root / "ShopFacade/dataset_train.txt").write_text(
        HEADER + "seq4/frame00009.png " + " ".join(f"{v:.9f}" for v in (*C, *wpqr)) + "\n")
    ds = Cambridge(root, "ShopFacade", "train")
    assert ds.paths == ["seq4/frame00009.png"] and ds.seq == [4] and ds.frame == [9]
    assert np.allclose(ds.x[0].numpy(), C, atol=1e-6)
    expected = r_wc.inv().as_quat()[[3, 0, 1, 2]]
    expected = expected * np.sign(expected[0])
    assert np.allclose(ds.q[0].numpy(), expected, atol=1e-6)
    R = quat_to_matrix(ds.q[0].double()).numpy()
    assert np.allclose(R, r_wc.as_matrix().T, atol=1e-6)
    # a world point seen by the camera maps back: X = C + R x_cam, with x_cam = R_wc (X - C)
    X = np.array([20.0, 4.0, 3.0])
    assert np.allclose(C + R @ (r_wc.as_matrix() @ (X - C)), X, atol=1e-5)


@pytest.mark.parametrize("body,match", [
    ("seq1/frame00001.png 1 2 3 1 0 0\n", "line 4: expected 8 fields"),
    ("seq1/frame00001.png 1 2 3 1 0 0 0 9\n", "line 4: expected 8 fields"),
    ("seq1/frame00001.png 1 2 3 1 0 0 0\nseq1/frame00002.png 1 2 nan 1 0 0 0\n", "line 5: .*non-finite"),
    ("seq1/frame00001.png 1 2 3 2 0 0 0\n", "line 4: .*unit quaternion"),
    ("", "matches no frames"),
])
def test_cambridge_bad_rows(cambridge, body, match):
    root, _ = cambridge
    (root / "ShopFacade/dataset_train.txt").write_text(HEADER + body)
    with pytest.raises(ValueError, match=match) as e:
        Cambridge(root, "ShopFacade", "train")
    assert "dataset_train.txt" in str(e.value)


def test_cambridge_names_without_numbers(cambridge):
    """Folders without digits are numbered in the sorted order of their names (a bare file's "" first), after
    the largest numbered folder of both split files (the test file's seq1); a file name without digits takes its
    line."""
    root, _ = cambridge
    rows = ["east/photo.png 1 2 3 1 0 0 0", "west/a.png 1 2 3 1 0 0 0", "east/b7.png 1 2 3 1 0 0 0", "top.png 1 2 3 1 0 0 0"]
    (root / "ShopFacade/dataset_train.txt").write_text(HEADER + "\n".join(rows) + "\n")
    ds = Cambridge(root, "ShopFacade", "train")
    assert ds.seq == [3, 4, 3, 2] and ds.frame == [4, 5, 7, 7]  # HEADER is 3 lines: rows start on line 4


def test_windows_line_endings_bom_and_stray_bytes(cambridge, seven):
    root, _ = cambridge
    f = root / "ShopFacade/dataset_train.txt"
    f.write_bytes(b"\xef\xbb\xbf" + f.read_text().replace("\n", "\r\n").encode() + b"\r\n")
    assert len(Cambridge(root, "ShopFacade", "train")) == 3
    (root / "ShopFacade/dataset_test.txt").write_bytes(HEADER.encode() + b"seq1/frame\xe900005.png 1 2 3 1 0 0 0\n")
    with pytest.raises(FileNotFoundError, match="frame"):
        Cambridge(root, "ShopFacade", "test")[0]
    root7, _ = seven
    (root7 / "chess/TestSplit.txt").write_bytes(b"sequence2\r\n\r\n")
    assert len(SevenScenes(root7, "chess", "test")) == 2


def test_cambridge_refuses_an_image_in_both_split_files(cambridge):
    """An edited copy whose test file lists a training image: refused from either split, naming the image (the
    official files share none; a folder such as Street's img_east may appear in both, its images may not)."""
    root, _ = cambridge
    train_rows = (root / "ShopFacade/dataset_train.txt").read_text().splitlines()[3:]
    with open(root / "ShopFacade/dataset_test.txt", "a") as f:
        f.write(train_rows[1] + "\n")
    for split in ("train", "test"):
        with pytest.raises(ValueError, match=r"both list 1 image\(s\), first seq2/frame00002.png"):
            Cambridge(root, "ShopFacade", split)


def test_cambridge_bad_files(cambridge):
    root, _ = cambridge
    (root / "ShopFacade/dataset_test.txt").write_text("seq1/frame00001.png 1 2 3 1 0 0 0\n")
    with pytest.raises(ValueError, match="dataset_test.txt, line 1: expected the 3-line header"):
        Cambridge(root, "ShopFacade", "test")
    (root / "ShopFacade/dataset_test.txt").unlink()
    with pytest.raises(FileNotFoundError, match="dataset_test.txt"):
        Cambridge(root, "ShopFacade", "test")
    with pytest.raises(FileNotFoundError, match="README"):
        Cambridge(root, "KingsCollege", "train")
    ds = Cambridge(root, "ShopFacade", "train")
    (root / "ShopFacade/seq3/frame00007.png").unlink()
    with pytest.raises(FileNotFoundError, match="seq3/frame00007.png"):
        ds[2]
    assert math.isclose(float(ds.q[1].norm()), 1.0, rel_tol=1e-6)


def test_cambridge_warns_of_an_absurd_position_and_max_position_drops_it(cambridge):
    root, _ = cambridge
    path = root / "ShopFacade/dataset_train.txt"
    lines = path.read_text().splitlines()
    lines[4] = lines[4].replace("10.000000", "3117382400.0", 1)  # a failed SfM position, as peers found one
    path.write_text("\n".join(lines) + "\n")
    with pytest.warns(UserWarning, match=r"dataset_train.txt: 1 row\(s\) with \|XYZ\| > 10000 m, first line 5 "
                                         r"\(3.12e\+09 m\).*max_position=10000"):
        kept = Cambridge(root, "ShopFacade", "train")
    assert len(kept) == 3 and kept.x[1, 0] > 1e9  # kept as published
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the test split has none; max_position drops the row quietly
        assert len(Cambridge(root, "ShopFacade", "test")) == 2
        assert Cambridge(root, "ShopFacade", "train", max_position=1e4).paths == [kept.paths[0], kept.paths[2]]


def test_a_root_that_is_a_file_is_named_as_a_file(seven):
    root, _ = seven
    with pytest.raises(FileNotFoundError, match=r"TrainSplit.txt is a file, not a folder"):
        SevenScenes(root / "chess" / "TrainSplit.txt", "chess", "train")


def test_naming_a_test_sequence_for_validation_warns_of_nothing_else(seven):
    """The error names sequence 2 as a test sequence; reading the test split to say so raises no count warning."""
    import warnings

    from rgsiam.data import holdout_sequences

    root, _ = seven
    train = SevenScenes(root, "chess", "train")  # 5 of the official 4000 frames: its own warning, filtered here
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        with pytest.raises(ValueError, match=r"\[2\] is a test sequence"):
            holdout_sequences(train, [2])
    assert [str(w.message) for w in seen] == []


def test_a_root_under_home_is_found_as_the_loaders_find_it(seven, monkeypatch):
    """``--root=~/data`` (bash leaves ``~`` after ``=``) passes the trainer's check, as the loaders expand it."""
    from rgsiam.build import check_root
    from rgsiam.config import Config

    root, _ = seven
    monkeypatch.setenv("HOME", str(root.parent))
    cfg = Config.preset("tiny", data="7scenes", scene="chess", root=f"~/{root.name}")
    check_root(cfg)
    assert len(SevenScenes(cfg.root, "chess", "train")) == 5
    with pytest.raises(FileNotFoundError, match="is not a folder"):
        check_root(cfg.replace(root="~/nothing-here"))


def test_each_loader_names_the_other_layout(seven, cambridge):
    (root7, _), (rootc, _) = seven, cambridge
    with pytest.raises(FileNotFoundError, match="Cambridge Landmarks layout: use --data cambridge"):
        SevenScenes(rootc, "ShopFacade", "train")
    with pytest.raises(FileNotFoundError, match="7-Scenes layout: use --data 7scenes"):
        Cambridge(root7, "chess", "train")


def test_cambridge_warns_of_an_image_listed_twice(cambridge):
    root, _ = cambridge
    path = root / "ShopFacade/dataset_train.txt"
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines + [lines[3]]) + "\n")  # the first row again, as line 7
    with pytest.warns(UserWarning, match=r"1 row\(s\) list an image already listed, first line 7 \(as line 4\)"):
        assert len(Cambridge(root, "ShopFacade", "train")) == 4


def test_sevenscenes_image_names_follow_the_pose_files(seven):
    root, _ = seven
    d = root / "chess/seq-03"
    for p in sorted(d.iterdir()):  # frame-000000.* -> frame-00000.*: five digits
        p.rename(d / p.name.replace("frame-0", "frame-", 1))
    tr = SevenScenes(root, "chess", "train")
    assert tr.paths[3:] == ["seq-03/frame-00000.color.png", "seq-03/frame-00001.color.png"]
    assert tr[3]["image"].shape == (3, 6, 8)
    with pytest.warns(UserWarning, match="chess//train: 5 frames, the official split has 4000"):
        SevenScenes(root, "chess/", "train")  # the scene named with a trailing slash is still chess


def test_share_images_refuses_uncached_datasets_a_cache_of_1_beside_true_and_a_copy_of_the_scene(seven):
    import shutil

    root, _ = seven
    with pytest.raises(ValueError, match="cached alike"):
        SevenScenes(root, "chess", "train").share_images(SevenScenes(root, "chess", "train"))
    with pytest.raises(ValueError, match="cached alike"):  # 1 == True, but cache=1 resizes to 1 pixel
        SevenScenes(root, "chess", "train", cache=1).share_images(SevenScenes(root, "chess", "train", cache=True))
    shutil.copytree(root / "chess", root / "copy" / "chess")  # the same paths in another folder
    with pytest.raises(ValueError, match="same frames of the same folder"):
        SevenScenes(root / "copy", "chess", "train", cache=True).share_images(
            SevenScenes(root, "chess", "train", cache=True))


def test_a_missing_scene_lists_the_folders_beside_it_but_not_hidden_ones(seven):
    root, _ = seven
    (root / ".ipynb_checkpoints").mkdir()
    with pytest.raises(FileNotFoundError, match=r"kitchen does not exist; folders in .*: \['chess'\]"):
        SevenScenes(root, "kitchen", "train")
