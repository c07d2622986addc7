"""Synthetic scenes: layouts on disk, determinism, reuse, atomic generation, aliasing, geometry of the camera."""

import hashlib
import json
import threading

import numpy as np
import pytest
import torch

from rgsiam.data import PairDataset, SyntheticScene, holdout_sequences, small_transforms
from rgsiam.data.scenes import camera_matrix
from rgsiam.geometry import matrix_to_quat, quat_to_matrix, rotation_error_deg

SMALL = dict(width=32, height=24, frames=6)  # even smaller than "tiny", for the repeated renders


def _digest(path):
    h = hashlib.sha256()
    for p in sorted(path.rglob("*")):
        if p.is_file() and p.name != "scene.json":
            h.update(p.relative_to(path).as_posix().encode() + p.read_bytes())
    return h.hexdigest()


def test_tiny_indoor_is_7scenes_layout():
    sc = SyntheticScene("indoor", "tiny")
    path = sc.ensure()  # the shared default root: made once, reused by every notebook and test
    root = path.parent
    meta = json.loads((path / "scene.json").read_text())
    p = meta["params"]
    assert meta["seed"] == 0 and meta["aliasing"] == "medium" and meta["complete"]
    assert meta["generation_seconds"] > 0 and meta["torch_threads"] >= 1
    assert (path / "seq-01/frame-000000.color.png").is_file()
    assert (path / f"seq-03/frame-{p['frames'] - 1:06d}.pose.txt").is_file()
    line = (path / "seq-01/frame-000000.pose.txt").read_text().splitlines()[3]
    assert line == "0.0000000e+000\t0.0000000e+000\t0.0000000e+000\t1.0000000e+000\t"
    assert (path / "TrainSplit.txt").read_text() == "sequence1\nsequence2\n"
    assert (path / "TestSplit.txt").read_text() == "sequence3\n"
    tr, te = sc.dataset("train", root=root), sc.dataset("test", root=root)
    assert len(tr) == 2 * p["frames"] and len(te) == p["frames"]
    assert tr[0]["image"].shape == (3, p["height"], p["width"])
    k = sc.intrinsics
    assert k["fx"] == pytest.approx(585 * p["width"] / 640) and k["cx"] == p["width"] / 2
    # the camera stays in the room's free space and consecutive frames are close (hand-held, steady rate)
    W, D, H = p["room"]
    assert (tr.x[:, 0] > 0).all() and (tr.x[:, 0] < W).all() and (tr.x[:, 2] > 1.0).all() and (tr.x[:, 2] < H).all()
    over_table = ((tr.x[:, 0] - W / 2).abs() < 0.6) & ((tr.x[:, 1] - D / 2).abs() < 0.4)
    assert not over_table.any()  # walks around the table, never through it
    step = (tr.x[1:p["frames"]] - tr.x[:p["frames"] - 1]).norm(dim=1)
    assert step.max() < 0.5 and step.mean() > 0.005
    pd = PairDataset(tr, "next")
    assert pd[0]["x_rel"].norm() < 0.5
    assert set(meta["stats"]) >= {"aliased_share", "retrieval_median_pos_m"}


def test_tiny_outdoor_is_cambridge_layout():
    sc = SyntheticScene("outdoor", "tiny")
    path = sc.ensure()
    root = path.parent
    lines = (path / "dataset_train.txt").read_text().splitlines()
    assert lines[:3] == ["Visual Landmark Dataset V1", "ImageFile, Camera Position [X Y Z W P Q R]", ""]
    assert lines[3].startswith("seq1/frame00001.png ") and len(lines[3].split()) == 8
    ds = sc.dataset("test", root=root, transform=small_transforms(32, False))
    assert ds.seq[0] == 3 and ds.frame[0] == 1 and ds[0]["image"].shape == (3, 32, 32)
    # the file's WPQR is world-to-camera and the loader conjugates it: q is camera-to-world, and its matrix's z
    # axis (the view direction) is close to horizontal for a pedestrian
    fwd = quat_to_matrix(ds.q)[:, :, 2]
    assert fwd[:, 2].abs().max() < 0.6
    extent = ds.x.max(0).values - ds.x.min(0).values
    assert extent[0] > 10  # a street tens of metres long


@pytest.mark.parametrize("kind", ["outdoor", "indoor"])
def test_round_trip_gives_the_renderers_camera_to_world_rotation(kind):
    """Render pose -> file (Cambridge's world-to-camera WPQR outdoors, 7-Scenes' camera-to-world matrix indoors)
    -> loader: q is the renderer's camera-to-world rotation for both layouts (one convention in rgsiam)."""
    sc = SyntheticScene(kind, "tiny")
    root = sc.ensure().parent
    trajs = sc.trajectories()
    for split in ("train", "test"):
        ds = sc.dataset(split, root=root)
        C = torch.cat([torch.from_numpy(trajs[s - 1][0][f - 1 if kind == "outdoor" else f])[None]
                       for s, f in zip(ds.seq, ds.frame)]).float()
        ypr = torch.cat([torch.from_numpy(trajs[s - 1][1][f - 1 if kind == "outdoor" else f])[None]
                         for s, f in zip(ds.seq, ds.frame)])
        R = torch.from_numpy(camera_matrix(ypr.numpy())).float()  # camera-to-world, as rendered
        assert torch.allclose(ds.x, C, atol=1e-5)
        assert rotation_error_deg(ds.q, matrix_to_quat(R)).max() < 1e-3  # 6 decimals in the file
        assert torch.allclose(quat_to_matrix(ds.q), R, atol=1e-5)


def test_determinism_reuse_and_parameters(tmp_path):
    a = SyntheticScene("indoor", "tiny", **SMALL)
    pa = a.ensure(tmp_path / "a")
    pb = SyntheticScene("indoor", "tiny", **SMALL).ensure(tmp_path / "b")
    assert pa.name == pb.name and _digest(pa) == _digest(pb)  # byte-identical PNGs and poses
    stamp = (pa / "scene.json").stat().st_mtime_ns
    assert a.ensure(tmp_path / "a") == pa and (pa / "scene.json").stat().st_mtime_ns == stamp  # reused
    c = SyntheticScene("indoor", "tiny", seed=1, **SMALL)
    d = SyntheticScene("indoor", "tiny", aliasing="none", **SMALL)
    e = SyntheticScene("indoor", "tiny", **dict(SMALL, noise=0.0))
    assert len({a.name, c.name, d.name, e.name}) == 4  # different parameters never share a folder
    assert _digest(c.ensure(tmp_path / "a")) != _digest(pa)


@pytest.mark.parametrize("kind", ["indoor", "outdoor"])
def test_more_sequences_leave_the_first_ones_bit_identical(tmp_path, kind):
    # Each sequence's path, blur, exposure and noise come from (seed, sequence) alone: a scene with more
    # sequences adds training sequences and keeps the others' frames and poses, test split included
    # (benchmarks/demo_levers.md, round 4, relies on it).
    a = SyntheticScene(kind, "tiny", **SMALL).ensure(tmp_path / "a")
    b = SyntheticScene(kind, "tiny", **dict(SMALL, sequences=5)).ensure(tmp_path / "b")
    assert a.name != b.name
    frames = sorted(p.relative_to(a).as_posix() for p in a.glob("*/*") if p.is_file())  # per-sequence folders
    assert len({n.split("/")[0] for n in frames}) == 3 and len(frames) >= 3 * SMALL["frames"]
    for n in frames:
        assert (b / n).read_bytes() == (a / n).read_bytes(), n
    assert len([d for d in b.iterdir() if d.is_dir()]) == 5  # two sequences more


@pytest.mark.parametrize("kind", ["indoor", "outdoor"])
def test_a_strided_scene_holds_every_kth_training_frame_byte_identical(tmp_path, kind):
    # train_stride keeps frames 0, k, 2k, ... of each training sequence not in dense_sequences, under their
    # numbers in the whole sequence and byte-identical to them (poses included); test sequences stay whole.
    # benchmarks/demo_levers.md, round 11, relies on it.
    frames = 10
    a = SyntheticScene(kind, "tiny", **dict(SMALL, frames=frames)).ensure(tmp_path / "a")
    b = SyntheticScene(kind, "tiny", **dict(SMALL, frames=frames, train_stride=3, dense_sequences=[2]))
    assert b.name != a.name and b.params["dense_sequences"] == [2]
    b = b.ensure(tmp_path / "b")
    assert json.loads((b / "scene.json").read_text())["frames"] == {"train": 4 + frames, "test": frames}
    files_a = sorted(p.relative_to(a).as_posix() for p in a.glob("*/*") if p.is_file())
    files_b = sorted(p.relative_to(b).as_posix() for p in b.glob("*/*") if p.is_file())
    per = len(files_a) // (3 * frames)  # files per frame: image and pose (indoor) or image (outdoor)
    first = "seq-01" if kind == "indoor" else "seq1"
    assert len([n for n in files_b if n.startswith(first + "/")]) == per * 4  # frames 0, 3, 6, 9
    assert len(files_b) == per * (4 + 2 * frames)  # sequence 2 (dense) and 3 (test) whole
    assert set(files_b) < set(files_a)
    for n in files_b:
        assert (b / n).read_bytes() == (a / n).read_bytes(), n
    if kind == "indoor":
        assert {n for n in files_b if n.startswith("seq-01/")} == {
            f"seq-01/frame-{i:06d}.{e}" for i in (0, 3, 6, 9) for e in ("color.png", "pose.txt")}
        train = SyntheticScene(kind, "tiny", **dict(SMALL, frames=frames, train_stride=3, dense_sequences=[2]))
        ds = train.dataset("train", root=tmp_path / "b")
        assert ds.frame[:4] == [0, 3, 6, 9] and len(ds) == 4 + frames
        fit_part, val = holdout_sequences(ds, [2])  # the dense sequence validates on every frame
        assert val.frame == list(range(frames)) and fit_part.frame == [0, 3, 6, 9]
        assert PairDataset(fit_part, "next").ref_index.tolist() == [1, 2, 3, 2]  # the next kept frame
    else:
        rows = (b / "dataset_train.txt").read_text().splitlines()[3:]
        assert [r.split()[0] for r in rows[:4]] == [f"seq1/frame{i + 1:05d}.png" for i in (0, 3, 6, 9)]
        assert set(rows) < set((a / "dataset_train.txt").read_text().splitlines()[3:])


def test_a_strided_scene_renders_the_same_in_workers_and_counts_only_its_kept_pixels(tmp_path, monkeypatch):
    from rgsiam.data import synthetic

    scene = SyntheticScene("indoor", "tiny", **dict(SMALL, frames=9, train_stride=3))  # 3 + 3 + 9 frames kept
    a, b = tmp_path / "serial", tmp_path / "parallel"
    serial, parallel = scene.write(a, processes=1), scene.write(b, processes=2)
    files = sorted(p.relative_to(a).as_posix() for p in a.rglob("*") if p.is_file() and p.name != "scene.json")
    assert len(files) == 2 * 15 + 2 and files == sorted(  # image and pose per frame, two split files
        p.relative_to(b).as_posix() for p in b.rglob("*") if p.is_file() and p.name != "scene.json")
    assert all((a / n).read_bytes() == (b / n).read_bytes() for n in files)
    assert serial["frames"] == parallel["frames"] == {"train": 6, "test": 9}
    monkeypatch.setattr(synthetic, "_usable_cores", lambda: 2)
    monkeypatch.setattr(synthetic, "PARALLEL_PIXELS", 20 * 32 * 24)  # above the 15 kept frames, below all 27
    assert scene.write(tmp_path / "auto", processes="auto")["processes"] == 1


def test_a_stride_of_one_is_the_scene_without_one_and_bad_strides_are_refused():
    plain = SyntheticScene("indoor", "tiny", **SMALL)
    assert SyntheticScene("indoor", "tiny", **dict(SMALL, train_stride=1, dense_sequences=[1])).name == plain.name
    assert SyntheticScene("indoor", "tiny", **dict(SMALL, train_stride=3, dense_sequences=[2, 1])).name == plain.name
    strided = SyntheticScene("indoor", "tiny", **dict(SMALL, train_stride=3))
    assert SyntheticScene("indoor", "tiny", **dict(SMALL, train_stride=3, dense_sequences=[])).name == strided.name
    for k in (0, -2, 1.5, True, "2"):
        with pytest.raises(ValueError, match="scene parameter train_stride=.* must be a positive integer"):
            SyntheticScene("indoor", "tiny", train_stride=k)
    for dense in ([3], [1, 1], [7], "1", [True], 1):  # sequence 3 is the tiny scene's test sequence
        with pytest.raises(ValueError, match=r"dense_sequences=.* must name distinct training sequences \(of \[1, 2\]\)"):
            SyntheticScene("indoor", "tiny", train_stride=2, dense_sequences=dense)
    s = SyntheticScene("indoor", "tiny", sequences=4, train_stride=4, dense_sequences=(4, 1))  # training 1, 2, 4
    assert s.params["dense_sequences"] == [1, 4]
    assert list(s.kept_frames(1, 9)) == list(range(9)) and list(s.kept_frames(3, 9)) == list(range(9))
    assert list(s.kept_frames(2, 9)) == [0, 4, 8]
    assert list(SyntheticScene("indoor", "tiny", train_stride=4).kept_frames(1, 9)) == [0, 4, 8]


@pytest.mark.parametrize("kind", ["indoor", "outdoor"])
def test_rendering_in_worker_processes_writes_the_same_bytes(tmp_path, kind, monkeypatch):
    """Sequences rendered side by side in two spawned workers give the serial render's files, byte for byte,
    and the same scene.json apart from the timing and the process count; small scenes stay in-process."""
    import concurrent.futures

    from rgsiam.data import synthetic

    pools = []

    class Spy(concurrent.futures.ProcessPoolExecutor):
        def __init__(self, n, **kw):
            pools.append(n)
            super().__init__(n, **kw)

    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", Spy)
    scene = SyntheticScene(kind, "tiny", **SMALL)
    serial = scene.write(tmp_path / "serial", processes=1)
    assert pools == []
    parallel = scene.write(tmp_path / "parallel", processes=2)
    assert pools == [2]  # the workers were used
    a, b = tmp_path / "serial", tmp_path / "parallel"
    def listing(root):
        return sorted(p.relative_to(root).as_posix() for p in root.rglob("*")
                      if p.is_file() and p.name != "scene.json")

    files = listing(a)
    assert len(files) >= 3 * SMALL["frames"] and files == listing(b)
    for n in files:
        assert (b / n).read_bytes() == (a / n).read_bytes(), n
    assert (serial["processes"], parallel["processes"]) == (1, 2)
    drop = ("generation_seconds", "processes")
    same = lambda meta: {k: v for k, v in meta.items() if k not in drop}  # noqa: E731
    assert same(serial) == same(parallel)
    auto = scene.write(tmp_path / "auto", processes="auto")  # a tiny scene is far below PARALLEL_PIXELS
    assert auto["processes"] == 1 and pools == [2]
    assert 3 * SMALL["frames"] * 32 * 24 < synthetic.PARALLEL_PIXELS
    assert synthetic.RENDER_PROCESSES == 1 and scene.write(tmp_path / "default")["processes"] == 1
    with pytest.raises(ValueError, match="processes must be"):
        scene.write(tmp_path / "bad", processes=0)


def test_a_tuple_override_is_rendered_once_and_reused(tmp_path):
    sc = SyntheticScene("indoor", "tiny", **SMALL, room=(4.0, 3.0, 2.5), test_sequences=(3,))
    assert sc.name == SyntheticScene("indoor", "tiny", **SMALL, room=[4.0, 3.0, 2.5], test_sequences=[3]).name
    path = sc.ensure(tmp_path)
    stamp = (path / "scene.json").stat().st_mtime_ns
    assert sc.is_valid(path) and sc.ensure(tmp_path) == path  # JSON's lists equal the tuples asked for
    assert (path / "scene.json").stat().st_mtime_ns == stamp


def test_ensure_expands_home_and_clears_what_a_killed_render_left(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    sc = SyntheticScene("indoor", "tiny", **SMALL)
    root = tmp_path / "home" / "scenes"
    root.mkdir(parents=True)
    for orphan in (f".{sc.name}.tmp-999-abc", f".{sc.name}.old-def"):  # a SIGKILLed render's folders
        (root / orphan).mkdir()
        (root / orphan / "rgb.png").write_bytes(b"x")
    other = root / f".{SyntheticScene('indoor', 'tiny', seed=5, **SMALL).name}.tmp-1-aaa"
    other.mkdir()
    assert sc.ensure("~/scenes") == root / sc.name  # not a literal "~" folder in the working directory
    assert sorted(p.name for p in root.iterdir() if not p.name.endswith(".lock")) == sorted([sc.name, other.name])
    assert sc.dataset("train", root="~/scenes").x.shape[0] > 0


def test_broken_scene_is_regenerated_and_races_end_valid(tmp_path, monkeypatch):
    sc = SyntheticScene("indoor", "tiny", **SMALL)
    path = sc.ensure(tmp_path)
    meta = json.loads((path / "scene.json").read_text())
    meta["complete"] = False
    (path / "scene.json").write_text(json.dumps(meta))
    assert not sc.is_valid(path)
    assert sc.ensure(tmp_path) == path and sc.is_valid(path)
    other = SyntheticScene("indoor", "tiny", seed=3, **SMALL)
    writes, real_write = [], SyntheticScene.write

    def counted_write(self, *a, **k):
        writes.append(self.name)
        return real_write(self, *a, **k)

    monkeypatch.setattr(SyntheticScene, "write", counted_write)
    out = []
    threads = [threading.Thread(target=lambda: out.append(other.ensure(tmp_path))) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(out) == 2 and out[0] == out[1] and other.is_valid(out[0])
    assert writes == [other.name]  # the lock: the second thread waited and found the scene done
    assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name or ".old-" in p.name]


def test_bad_settings():
    with pytest.raises(ValueError, match="aliasing"):
        SyntheticScene("indoor", "tiny", aliasing="extreme")
    with pytest.raises(ValueError, match="unknown scene parameter"):
        SyntheticScene("indoor", "tiny", frame=3)
    with pytest.raises(ValueError, match="kind"):
        SyntheticScene("kitchen", "tiny")
    with pytest.raises(ValueError, match="test_sequences"):
        SyntheticScene("indoor", "tiny", test_sequences=[1, 2, 3])
    for tests in ([1.5], [3, 3], "3", 3, [True]):  # had rendered a broken split, or failed with a TypeError
        with pytest.raises(ValueError, match="test_sequences .* must be distinct sequence numbers"):
            SyntheticScene("indoor", "tiny", test_sequences=tests)
    for seed in (-1, 2**32, 1.5, True, 2**32 - 17):  # 1.5 had become seed 1; outdoor adds 17
        with pytest.raises(ValueError, match="seed must be an integer"):
            SyntheticScene("outdoor", "tiny", seed=seed)
    assert SyntheticScene("indoor", "tiny", seed=np.int64(2)).seed == 2


@pytest.mark.parametrize("kind, value, message", [
    ("indoor", dict(frames=-5), "frames=-5 must be a positive integer"),
    ("indoor", dict(width=0), "width=0 must be a positive integer"),
    ("outdoor", dict(sequences=2.5), "sequences=2.5 must be a positive integer"),
    ("indoor", dict(blur_prob=1.5), r"blur_prob=1.5 must be in \[0, 1\]"),
    ("outdoor", dict(fps=0), "fps=0 must be positive"),
    ("indoor", dict(momentum=0.0), "momentum=0.0 must be positive"),
    ("indoor", dict(noise=-0.1), "noise=-0.1 must be at least 0"),
    ("outdoor", dict(speed=-1.0), "speed=-1.0 must be at least 0"),
    ("outdoor", dict(fog=float("nan")), "fog=nan must be a finite number"),
    ("indoor", dict(room=[4, 3]), r"room=\[4, 3\] must be \[width, depth, height\]"),
    ("indoor", dict(room=[4, -3, 2.5]), "room=.* all positive"),
    ("indoor", dict(eye_height=[3.0, 3.5]), r"eye_height=\[3.0, 3.5\] must be inside \(0, 2.5\)"),
    ("indoor", dict(look_height=[2, 1]), "look_height=.* low <= high"),
    ("indoor", dict(wall_margin=3.0), "wall_margin=3.0 must be less than half the room's smaller side"),
    ("outdoor", dict(street_length=2), "street_length=2 must be more than 6 m"),
    ("outdoor", dict(half_width=0.5), "half_width=0.5 must be more than 1.5 m"),
    ("indoor", dict(frames=True), "frames=True must be a positive integer"),  # a bool is no count
    # the edges of the ranges
    ("indoor", dict(wall_margin=1.5), r"wall_margin=1.5 must be less than half the room's smaller side \(1.5 m\)"),
    ("indoor", dict(eye_height=[1.2, 2.5]), r"eye_height=\[1.2, 2.5\] must be inside \(0, 2.5\)"),
    ("outdoor", dict(street_length=6.0), "street_length=6.0 must be more than 6 m"),
    ("outdoor", dict(half_width=1.5), "half_width=1.5 must be more than 1.5 m"),
])
def test_scene_parameters_out_of_range_are_refused_naming_them(kind, value, message):
    with pytest.raises(ValueError, match=f"scene parameter {message}"):
        SyntheticScene(kind, "tiny", **value)
    SyntheticScene(kind, "tiny", frames=1, blur_prob=0.0, noise=0.0, speed=0.0)  # the ranges' edges (still camera)


def test_aliasing_levels_repeat_objects():
    def boxes(level, kind="indoor"):
        sc = SyntheticScene(kind, "tiny", aliasing=level)
        sc.trajectories()
        b = sc._world[0]
        return b, dict(zip(b.names, b.tex.tolist()))

    b0, t0 = boxes("none")
    _, t2 = boxes("medium")
    b3, t3 = boxes("high")
    posters = ["poster_y0", "poster_yD", "poster_x0"]
    assert len({max(t0[p]) for p in posters}) == 3 and len({max(t2[p]) for p in posters}) == 1  # front photo
    assert t2["cabinet1"][3] == t2["cabinet2"][2]  # identical cabinet fronts in opposite corners
    assert "sideboard_twin" in b3.names and "landmark" in b3.names and len(b3.names) > len(b0.names)
    o0, _ = boxes("none", "outdoor")
    o3, _ = boxes("high", "outdoor")
    fronts0 = {tuple(t) for n, t in zip(o0.names, o0.tex.tolist()) if n.startswith("building")}
    fronts3 = {tuple(t) for n, t in zip(o3.names, o3.tex.tolist()) if n.startswith("building")}
    assert len(fronts3) <= 2 < len(fronts0)


def test_high_rooms_twins_are_their_objects_turned_180_degrees():
    # every "_twin" is its object rotated 180 degrees about the room's vertical axis: corners mapped through the
    # centre, x and y faces exchanged (the sideboard's tiled front then faces the room from the other wall)
    sc = SyntheticScene("indoor", "tiny", aliasing="high")
    sc.trajectories()
    b = sc._world[0]
    assert b.lo[b.shell].tolist() == [0, 0, 0]
    W, D = b.hi[b.shell, :2].tolist()
    idx = {n: i for i, n in enumerate(b.names)}
    twins = [n for n in b.names if n.endswith("_twin")]
    assert len(twins) == 3
    turned = [1, 0, 3, 2, 4, 5]  # -x, +x, -y, +y, -z, +z after the turn
    for n in twins:
        i, j = idx[n[:-5]], idx[n]
        lo, hi = b.lo[i].tolist(), b.hi[i].tolist()
        assert b.lo[j].tolist() == pytest.approx([W - hi[0], D - hi[1], lo[2]])
        assert b.hi[j].tolist() == pytest.approx([W - lo[0], D - lo[1], hi[2]])
        assert b.tex[j].tolist() == [b.tex[i, k].item() for k in turned]
    side, twin = b.tex[idx["sideboard"]].tolist(), b.tex[idx["sideboard_twin"]].tolist()
    assert twin[1] == side[0] != twin[0]  # the tiles on +x of the twin by the x = 0 wall


def test_textures_are_bundled_photographs():
    from rgsiam.data.textures import PHOTOS, photo, texture_sources

    src = texture_sources()
    assert set(src) == set(PHOTOS) and all(v != "procedural stand-in" for v in src.values())  # no download needed
    img = photo("astronaut", 32)
    assert img.shape == (3, 32, 32) and 0 <= img.min() and img.max() <= 1 and img.std() > 0.05


def test_camera_matrix_convention():
    R = torch.from_numpy(camera_matrix(torch.tensor([[0.0, 0.0, 0.0], [1.0, 0.3, 0.1]]).numpy()))
    assert torch.allclose(R[0], torch.tensor([[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]], dtype=R.dtype))  # looks along +x
    assert torch.allclose(R[1].T @ R[1], torch.eye(3, dtype=R.dtype), atol=1e-6) and torch.det(R[1]) > 0


def test_an_empty_room_renders_its_shell():
    from rgsiam.data.render import BoxBuilder, Lighting, pixel_rays, render
    from rgsiam.data.textures import TextureAtlas

    at = TextureAtlas(8)
    grey = at.add("grey", torch.full((3, 8, 8), 0.5))
    b = BoxBuilder()
    b.add("room", (-5, -5, -5), (5, 5, 5), grey, shell=True)  # no furniture: the slab test has no solid box
    flat, off, n = at.build()
    R = torch.from_numpy(camera_matrix(torch.zeros(1, 3).numpy())).float()
    img = render(b.build(), (flat, off, n, 8), Lighting(ambient=1.0), R, torch.zeros(1, 3),
                 pixel_rays(8, 6, 6.0, 6.0, 4.0, 3.0), 6.0)
    assert torch.allclose(img, torch.full_like(img, 0.5), atol=0.02)  # every ray meets the grey walls


def test_rendered_image_matches_pose_convention():
    """A red box to the camera's right and below its axis shows up right of and below the image centre."""
    from rgsiam.data.render import BoxBuilder, Lighting, pixel_rays, render
    from rgsiam.data.textures import TextureAtlas

    at = TextureAtlas(8)
    grey = at.add("grey", torch.full((3, 8, 8), 0.5))
    red = at.add("red", torch.tensor([1.0, 0.0, 0.0])[:, None, None].expand(3, 8, 8).clone())
    b = BoxBuilder()
    b.add("room", (-5, -5, -5), (5, 5, 5), grey, shell=True)
    b.add("target", (2.9, -1.2, -0.6), (3.1, -0.8, -0.4), red)  # ahead (+x), right (-y), below (-z)
    flat, off, n = at.build()
    R = torch.from_numpy(camera_matrix(torch.zeros(1, 3).numpy())).float()  # looks along +x
    W, H, f = 40, 30, 30.0
    img = render(b.build(), (flat, off, n, 8), Lighting(ambient=1.0), R, torch.zeros(1, 3), pixel_rays(W, H, f, f, W / 2, H / 2), f)
    mask = (img[0, :, 0] > 0.9) & (img[0, :, 1] < 0.1)
    v, u = torch.div(mask.nonzero()[:, 0], W, rounding_mode="floor"), mask.nonzero()[:, 0] % W
    assert mask.sum() > 2
    # projection by the pinhole model with the camera-to-world pose: u = fx * X/Z + cx, v = fy * Y/Z + cy
    Xc = R[0].T @ torch.tensor([3.0, -1.0, -0.5])
    assert abs(u.float().mean() + 0.5 - (f * Xc[0] / Xc[2] + W / 2)) < 1.0
    assert abs(v.float().mean() + 0.5 - (f * Xc[1] / Xc[2] + H / 2)) < 1.0
    assert u.float().mean() > W / 2 and v.float().mean() > H / 2


@pytest.mark.parametrize("train", [True, False])
def test_cached_items_are_bit_identical_to_uncached(train):
    """cache=True also keeps the output of the transform's deterministic leading steps (ToImage, ToDtype, Resize,
    and for the test transform everything): the items, random crops included, must not change."""
    from torchvision.transforms import v2

    scene = SyntheticScene(kind="indoor", size="tiny")
    t = small_transforms(32, train, resize=36)
    cached, plain = scene.dataset("train", transform=t, cache=True), scene.dataset("train", transform=t, cache=False)
    for epoch in range(2):  # the second pass reads the cache
        torch.manual_seed(epoch)
        a = [cached[i]["image"] for i in range(len(cached))]
        torch.manual_seed(epoch)
        b = [plain[i]["image"] for i in range(len(plain))]
        assert all(torch.equal(x, y) and type(x) is type(y) for x, y in zip(a, b))
    assert len(cached._prefix_cache) == len(cached) and not plain._prefix_cache
    prefix, rest = cached._split()
    assert [type(s) for s in prefix.transforms][:3] == [v2.ToImage, v2.ToDtype, v2.Resize]
    assert (rest is not None) == train  # the random crop and what follows it run on every access
    # what a caller gets is a copy: modifying it leaves the cache alone
    first = cached[0]["image"]
    first.zero_()
    torch.manual_seed(5)
    again = cached[0]["image"]
    torch.manual_seed(5)
    assert torch.equal(again, plain[0]["image"]) and again.abs().sum() > 0
    # a new transform replaces the cached prefix outputs
    cached.transform = small_transforms(16, train, resize=20)
    assert cached[0]["image"].shape[-1] == 16 and len(cached._prefix_cache) == 1


def test_jitter_is_photometric_and_training_only():
    """jitter=j: brightness, contrast and saturation factors in [1-j, 1+j] after the crop, training transform
    only. The crop is the same one (same seed, same place), every image changes, the test transform is
    unchanged, cached and uncached items agree, and j outside [0, 1) is refused."""
    scene = SyntheticScene(kind="indoor", size="tiny")
    plain_t, jit_t = small_transforms(32, True, resize=36), small_transforms(32, True, resize=36, jitter=0.4)
    assert str(small_transforms(32, False, resize=36, jitter=0.4)) == str(small_transforms(32, False, resize=36))
    ds = scene.dataset("train", transform=plain_t, cache=True)
    jit = scene.dataset("train", transform=jit_t, cache=True)
    diffs = []
    for i in range(6):
        torch.manual_seed(i)
        a = ds[i]["image"]
        torch.manual_seed(i)
        b = jit[i]["image"]
        assert a.shape == b.shape == (3, 32, 32)
        diffs.append((a - b).abs().mean().item())
    # the same crop: with factors of 1 +- 1e-6 the jittered transform gives the plain crop itself (a shifted
    # crop would differ by whole pixels), so jitter draws its factors after the crop and moves nothing
    near_one = scene.dataset("train", transform=small_transforms(32, True, resize=36, jitter=1e-6), cache=True)
    for i in range(6):
        torch.manual_seed(i)
        a = ds[i]["image"]
        torch.manual_seed(i)
        torch.testing.assert_close(near_one[i]["image"], a, atol=1e-4, rtol=0)
    assert min(diffs) > 1e-3  # every image changed
    torch.manual_seed(0)
    cached = jit[0]["image"]
    torch.manual_seed(0)
    assert torch.equal(cached, scene.dataset("train", transform=jit_t, cache=False)[0]["image"])
    for bad in (-0.1, 1.0):
        with pytest.raises(ValueError, match="jitter"):
            small_transforms(32, True, jitter=bad)


@pytest.fixture
def no_skimage(monkeypatch):
    """Texture lookups as on a machine without scikit-image (photograph caches cleared before and after)."""
    from rgsiam.data import textures

    real = textures._photo_file
    monkeypatch.setattr(textures, "_photo_file", lambda n: None if textures.PHOTOS[n][0] == "skimage" else real(n))
    monkeypatch.setattr(textures, "_WARNED", set())
    textures._photo.cache_clear()
    yield textures
    textures._photo.cache_clear()


def test_missing_scikit_image_warns_once_naming_the_fix(no_skimage):
    with pytest.warns(UserWarning, match="pip install scikit-image") as rec:
        a = no_skimage.photo("brick", 16)
        no_skimage.photo("grass", 16)  # a second stand-in: no second warning
    assert len([w for w in rec if "scikit-image" in str(w.message)]) == 1
    assert a.shape == (3, 16, 16)
    assert no_skimage.texture_sources()["brick"] == no_skimage.STAND_IN
    assert no_skimage.texture_sources()["grace_hopper"] != no_skimage.STAND_IN  # matplotlib's is still there


def _rewrite_textures(path, textures):
    meta = json.loads((path / "scene.json").read_text())
    if textures is None:
        meta.pop("textures")
    else:
        meta["textures"] = textures
    (path / "scene.json").write_text(json.dumps(meta))


def test_a_cached_scene_is_valid_only_for_the_texture_sources_it_was_rendered_with(tmp_path, monkeypatch):
    from rgsiam.data import textures

    sc = SyntheticScene("indoor", "tiny", **SMALL)
    path = sc.ensure(tmp_path)
    photographic = json.loads((path / "scene.json").read_text())["textures"]
    assert all(v != textures.STAND_IN for v in photographic.values())  # recorded when rendering
    assert sc.is_valid(path)
    stand_ins = {n: textures.STAND_IN if n != "grace_hopper" else v for n, v in photographic.items()}
    # this machine photographic, the cache rendered with stand-ins: rejected
    _rewrite_textures(path, stand_ins)
    assert not sc.is_valid(path)
    # a scene.json without the record (older scenes) counts as photographic
    _rewrite_textures(path, None)
    assert sc.is_valid(path)
    # the other direction: this machine has no scikit-image
    monkeypatch.setattr("rgsiam.data.synthetic.texture_sources", lambda: dict(stand_ins))
    assert not sc.is_valid(path)
    _rewrite_textures(path, photographic)
    assert not sc.is_valid(path)
    _rewrite_textures(path, {n: "/elsewhere/" + n if v == textures.STAND_IN else v for n, v in stand_ins.items()})
    assert not sc.is_valid(path)
    _rewrite_textures(path, stand_ins)
    assert sc.is_valid(path)
    # paths are machine-specific, only the kind counts
    monkeypatch.setattr("rgsiam.data.synthetic.texture_sources", lambda: {n: "/other/site-packages/" + n
                                                                          for n in photographic})
    _rewrite_textures(path, photographic)
    assert sc.is_valid(path)


def test_ensure_re_renders_a_scene_cached_from_the_other_texture_sources(tmp_path, monkeypatch):
    from rgsiam.data import textures

    def sc():  # a new object each time: one keeps its texture atlas once it has rendered
        return SyntheticScene("indoor", "tiny", **SMALL)

    path = sc().ensure(tmp_path)
    photographic = _digest(path)
    real = textures._photo_file
    monkeypatch.setattr(textures, "_photo_file", lambda n: None if textures.PHOTOS[n][0] == "skimage" else real(n))
    monkeypatch.setattr(textures, "_WARNED", set())
    textures._photo.cache_clear()
    try:
        with pytest.warns(UserWarning, match="pip install scikit-image"):
            assert sc().ensure(tmp_path) == path  # same name, re-rendered with stand-ins
        assert json.loads((path / "scene.json").read_text())["textures"]["brick"] == textures.STAND_IN
        stand_ins = _digest(path)
        assert stand_ins != photographic
        assert sc().ensure(tmp_path) == path and _digest(path) == stand_ins  # reused in the same environment
        monkeypatch.undo()  # scikit-image back: the stand-in scene is replaced by the photographic one
        textures._photo.cache_clear()
        assert sc().ensure(tmp_path) == path and _digest(path) == photographic
    finally:
        monkeypatch.undo()
        textures._photo.cache_clear()


def test_aliased_pair_refuses_a_stride_longer_than_a_sequence():
    """The neighbours' median needs two frames of one sequence in the subsample; without them it was a silent NaN."""
    from rgsiam.scene_checks import aliased_pair

    assert aliased_pair("indoor", "tiny", stride=30, min_distance=0.3)["next_median_gist"] > 0
    with pytest.raises(ValueError, match="stride 60 leaves no two frames of one sequence"):
        aliased_pair("indoor", "tiny", stride=60, min_distance=0.3)
    for bad in (0, -1.0):  # at 0 the "pair" was a frame and itself, GIST distance 0
        with pytest.raises(ValueError, match="min_distance must be > 0"):
            aliased_pair("indoor", "tiny", stride=30, min_distance=bad)


def test_progress_shows_a_bar_over_the_sequences_and_writes_the_same_bytes(tmp_path, capsys):
    scene = SyntheticScene("indoor", "tiny", **SMALL)
    quiet = scene.ensure(tmp_path / "quiet")
    assert capsys.readouterr().err == ""  # silent by default: notebook outputs must not depend on the cache
    shown = scene.ensure(tmp_path / "shown", progress=True)
    err = capsys.readouterr().err
    assert f"render {scene.name}" in err and "3/3" in err and "sequence" in err
    assert _digest(shown) == _digest(quiet)


def test_a_scene_root_that_is_a_file_is_named_in_one_line(tmp_path, monkeypatch):
    """``--root`` (or RGSIAM_DATA) pointing at a file: mkdir's bare "[Errno 17] File exists" named no option."""
    (tmp_path / "last.pt").write_text("a checkpoint")
    for root in (tmp_path / "last.pt", tmp_path / "last.pt" / "deeper"):
        with pytest.raises(NotADirectoryError, match=r"scene root .* \(--root, or RGSIAM_DATA\): .*last.pt is a file"):
            SyntheticScene("indoor", "tiny").ensure(root)
    monkeypatch.setenv("RGSIAM_DATA", str(tmp_path / "last.pt"))
    with pytest.raises(NotADirectoryError, match="is a file, not a folder"):
        SyntheticScene("indoor", "tiny").ensure()
    assert (tmp_path / "last.pt").read_text() == "a checkpoint"


# ---- from a mutation review of the renderer and the scene builders (each test fails on its mutant) ----


def _atlas(**colours):
    from rgsiam.data.textures import TextureAtlas

    at = TextureAtlas(8)
    ids = {k: at.add(k, torch.tensor(v, dtype=torch.float32)[:, None, None].expand(3, 8, 8).clone())
           for k, v in colours.items()}
    flat, off, n = at.build()
    return (flat, off, n, 8), ids


def test_pixel_rays_pass_through_pixel_centres():
    from rgsiam.data.render import pixel_rays

    want = torch.tensor([[-0.5, -0.5, 1.0], [0.5, -0.5, 1.0], [-0.5, 0.5, 1.0], [0.5, 0.5, 1.0]])
    assert torch.equal(pixel_rays(2, 2, 1.0, 1.0, 1.0, 1.0), want)  # row-major, u then v, z = 1


def test_a_point_light_lights_the_face_turned_towards_it():
    """A white face 1 m ahead, lit by a unit light at the camera (radius 1 m), ambient 0.2: 0.2 + 1 / (1 + 1)."""
    from rgsiam.data.render import BoxBuilder, Lighting, cast

    atlas, ids = _atlas(white=(1.0, 1.0, 1.0))
    b = BoxBuilder()
    b.add("wall", (1, -1, -1), (2, 1, 1), ids["white"])
    light = Lighting(ambient=0.2, lights=torch.tensor([[0.0, 0.0, 0.0, 1.0]]), radius=1.0)
    col = cast(b.build(), atlas, light, torch.zeros(1, 3), torch.tensor([[1.0, 0.0, 0.0]]), 10.0)
    assert torch.allclose(col, torch.full((1, 3), 0.7), atol=1e-4)


def test_a_room_seen_from_inside_shows_the_wall_a_ray_reaches():
    """In a shell room a ray along +x from the centre meets the +x wall (green), not the -x one (red)."""
    from rgsiam.data.render import BoxBuilder, Lighting, cast

    atlas, ids = _atlas(grey=(0.5, 0.5, 0.5), red=(1.0, 0.0, 0.0), green=(0.0, 1.0, 0.0))
    b = BoxBuilder()
    b.add("room", (0, 0, 0), (4, 4, 4), ids["grey"], shell=True,
          faces={"-x": (ids["red"], 1.0, 1.0), "+x": (ids["green"], 1.0, 1.0)})
    origin, dirs = torch.full((2, 3), 2.0), torch.tensor([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    col = cast(b.build(), atlas, Lighting(ambient=1.0), origin, dirs, 10.0)
    assert torch.allclose(col, torch.tensor([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]), atol=1e-4)


def test_camera_matrix_pitch_up_raises_the_optical_axis():
    R = camera_matrix(np.array([[0.0, 0.3, 0.0]]))[0]
    assert np.allclose(R[:, 2], [np.cos(0.3), 0.0, np.sin(0.3)])  # forward: +x tilted up by 0.3 rad


def test_the_street_s_buildings_depend_on_the_seed():
    from rgsiam.data.scenes import build_outdoor

    p = SyntheticScene(kind="outdoor", size="tiny").params
    a, b = (build_outdoor(p, "medium", seed)[0] for seed in (0, 1))
    assert a.names != b.names or not torch.equal(a.hi, b.hi)  # other buildings, or the same ones sized otherwise
    assert torch.equal(a.hi, build_outdoor(p, "medium", 0)[0].hi)  # and the same seed, the same street


def _small_scene(**params):
    """The tiny indoor scene at 24x18 px (fast to render) with ``params`` overriding its own."""
    scene = SyntheticScene(kind="indoor", size="tiny", width=24, height=18, **params)
    C, ypr = scene.trajectories()[0]
    return scene, C[:4], ypr[:4]


def test_each_sequence_draws_its_own_exposure_drift_and_blur():
    scene, C, ypr = _small_scene(noise=0.0)
    one, two = scene.render_sequence(1, C, ypr), scene.render_sequence(2, C, ypr)  # one path, two sequences
    assert not np.array_equal(one, two)
    assert np.array_equal(one, scene.render_sequence(1, C, ypr))  # and the same sequence again is the same


def test_each_frame_draws_its_own_noise():
    noisy, C, ypr = _small_scene(noise=0.05, exposure_std=0.0, blur_prob=0.0)
    clean, _, _ = _small_scene(noise=0.0, exposure_std=0.0, blur_prob=0.0)
    still_C, still_ypr = np.repeat(C[:1], 2, 0), np.repeat(ypr[:1], 2, 0)  # two frames of one pose
    residual = noisy.render_sequence(1, still_C, still_ypr).astype(int) - clean.render_sequence(1, still_C, still_ypr)
    assert residual[0].any() and not np.array_equal(residual[0], residual[1])


def test_a_blurred_frame_averages_towards_the_next_pose():
    """With every frame blurred over the whole interval in two samples, frame i is the mean of the sharp frames i
    and i + 1 (the shutter opens at frame i's pose and closes at the next one's)."""
    blur, C, ypr = _small_scene(noise=0.0, exposure_std=0.0, blur_prob=1.0, blur_samples=2, blur_exposure=1.0)
    sharp, _, _ = _small_scene(noise=0.0, exposure_std=0.0, blur_prob=0.0)
    b, s = blur.render_sequence(1, C, ypr).astype(float), sharp.render_sequence(1, C, ypr).astype(float)
    assert np.abs(b[0] - (s[0] + s[1]) / 2).max() <= 1.0  # uint8 rounding
    assert np.abs(b[0] - (s[0] + s[1]) / 2).mean() < np.abs(b[0] - s[0]).mean() / 4


def test_retrieval_stats_by_hand():
    """One test frame 0.1 m from training frame 0 whose thumbnail equals training frame 1's, 5 m away: it is
    covered (a training frame is near in pose) and its look-alike is far, so the scene's aliased share is 1."""
    from rgsiam.data.synthetic import _retrieval_stats

    thumbs = torch.tensor([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 1.0, 0, 0]])
    x = torch.tensor([[0.0, 0, 0], [5.0, 0, 0], [0.1, 0, 0]])
    q = torch.tensor([[1.0, 0, 0, 0]] * 3)
    st = _retrieval_stats(thumbs, x, q, ["train", "train", "test"], "indoor")
    assert (st["retrieval_median_pos_m"], st["covered_share"], st["aliased_share"]) == (4.9, 1.0, 1.0)
    assert st["mean_pose_median_pos_m"] == 2.4 and st["spatial_extent_m"] == [5.0, 0.0, 0.0]


def _front_textures(boxes, prefix: str) -> list[int]:
    """The street-facing face's texture of every box named ``prefix<k>`` (front -y on the +y side, +y on the -y)."""
    return [int(boxes.tex[i][2 if boxes.hi[i][1] > 0 else 3]) for i, n in enumerate(boxes.names)
            if n.startswith(prefix)]


def test_aliasing_levels_repeat_what_they_say():
    """The look-alikes each level is documented to add (data/README): posters in the room (none: 4 distinct,
    low: one duplicate, medium: three alike, high: all alike), facades and signs in the street (none: all
    distinct; low: one duplicate facade and sign; medium: two designs)."""
    from collections import Counter

    from rgsiam.data.scenes import _indoor_textures, build_outdoor

    posters = {a: _indoor_textures(16, a)[3] for a in ("none", "low", "medium", "high")}
    assert [sorted(Counter(p).values()) for p in posters.values()] == [[1, 1, 1, 1], [1, 1, 2], [1, 3], [4]]
    p = SyntheticScene(kind="outdoor", size="tiny").params
    fronts = {a: Counter(_front_textures(build_outdoor(p, a, 0)[0], "building")) for a in ("none", "low", "medium")}
    signs = {a: Counter(_front_textures(build_outdoor(p, a, 0)[0], "sign")) for a in ("none", "low")}
    assert max(fronts["none"].values()) == 1 and sorted(fronts["low"].values())[-2:] == [1, 2]
    assert len(fronts["medium"]) == 2
    assert max(signs["none"].values()) == 1 and sorted(signs["low"].values())[-1] == 2


def test_the_camera_looks_towards_the_table():
    """The indoor walk's gaze turns to the wandering target near the table: for every sequence of the tiny room,
    95 % of the frames look within 70 degrees of the look box's centre (36-66 on the cpu room; swapped atan2
    arguments put it behind the camera, 90-180)."""
    scene = SyntheticScene(kind="indoor", size="tiny")
    for C, ypr in scene.trajectories():
        look = scene._world[4]
        to = (look[0] + look[1])[:2] / 2 - C[:, :2]
        forward = np.stack([np.cos(ypr[:, 0]), np.sin(ypr[:, 0])], 1)
        angle = np.degrees(np.arccos(np.clip((to * forward).sum(1) / np.linalg.norm(to, axis=1), -1, 1)))
        assert np.percentile(angle, 95) < 70


def test_family_posters_show_their_photo_to_the_room():
    """Each pretraining-family poster carries a photo on its face towards the room and on no other face."""
    from rgsiam.data.family import FamilyScene

    for index in range(3):
        scene = FamilyScene("indoor", index, width=48, height=36, frames=6, sequences=2, texture_size=64)
        scene.trajectories()
        boxes, atlas = scene._world[0], scene._world[1]
        photo = {i for i, n in enumerate(atlas.names) if n.startswith("photo_")}
        room_lo = boxes.lo[boxes.shell]
        posters = [i for i, n in enumerate(boxes.names) if n.startswith("poster")]
        assert posters
        for i in posters:
            lo, hi = boxes.lo[i], boxes.hi[i]
            thin = int(torch.argmin(hi - lo))  # the axis across the wall
            inward = 2 * thin + (1 if torch.isclose(lo[thin], room_lo[thin], atol=1e-3) else 0)  # -x,+x,-y,+y order
            faces = [int(t) in photo for t in boxes.tex[i]]
            assert faces[inward] and sum(faces) == 1, (boxes.names[i], faces)


def test_the_gaze_turns_the_short_way_round():
    """The walk's smoothed yaw follows its target by the wrapped difference: where the direction to the target
    crosses +-180 degrees (it does in the cpu room) the camera turns a few degrees, not nearly a full circle.
    Every frame-to-frame yaw change stays below 0.5 rad (at most 0.14 in the cpu room; 1.56 unwrapped)."""
    import math

    for _, ypr in SyntheticScene(kind="indoor", size="cpu").trajectories():
        step = [abs(math.remainder(d, 2 * math.pi)) for d in np.diff(ypr[:, 0])]
        assert max(step) < 0.5


def test_value_noise_spans_zero_to_one_and_depends_on_the_seed():
    from rgsiam.data.textures import value_noise

    a = value_noise(32, 0)
    assert a.shape == (32, 32) and a.min().item() == 0.0 and a.max().item() == pytest.approx(1.0, abs=1e-6)
    assert torch.equal(a, value_noise(32, 0)) and not torch.equal(a, value_noise(32, 1))


def test_photographs_are_cropped_to_their_centre_square():
    from PIL import Image

    from rgsiam.data.textures import _photo_file, photo

    img = np.asarray(Image.open(_photo_file("chelsea")).convert("RGB"))  # 451 x 300: wider than tall
    h, w = img.shape[:2]
    s = min(h, w)
    top, left = (h - s) // 2, (w - s) // 2
    centre = Image.fromarray(img[top:top + s, left:left + s]).resize((32, 32), Image.LANCZOS)
    want = torch.from_numpy(np.asarray(centre).copy()).permute(2, 0, 1).float() / 255
    assert w > h and torch.allclose(photo("chelsea", 32), want)


def test_stand_ins_differ_from_one_photograph_to_the_next(no_skimage):
    with pytest.warns(UserWarning, match="scikit-image"):
        brick, grass = no_skimage.photo("brick", 16), no_skimage.photo("grass", 16)
    assert not torch.allclose(brick, grass)


def test_tiles_alternate_along_both_axes():
    from rgsiam.data.textures import tiles

    t = tiles(32, 4, seed=0, c1=(0.8, 0.8, 0.8), c2=(0.2, 0.2, 0.2))
    centre = [[t[0, 8 * r + 4, 8 * c + 4].item() for c in range(2)] for r in range(2)]  # tile centres
    assert centre[0][0] > 0.6 and centre[1][1] > 0.6 and centre[0][1] < 0.3 and centre[1][0] < 0.3


def test_texture_atlas_adds_a_name_once_and_stacks_each_mip_level_down_to_min_size():
    from rgsiam.data.textures import TextureAtlas

    at = TextureAtlas(8, min_size=4)
    a = torch.rand(3, 8, 8)
    assert at.add("a", a) == 0 and at.add("b", torch.rand(3, 8, 8)) == 1 and at.add("a", torch.zeros(3, 8, 8)) == 0
    flat, off, n = at.build()
    assert n == 2 and off.tolist() == [0, 2 * 64] and flat.shape == (2 * 64 + 2 * 16, 3)  # levels 8 and 4 only
    assert torch.equal(flat[:64].reshape(8, 8, 3).permute(2, 0, 1), a)
    level1 = flat[128:144].reshape(4, 4, 3).permute(2, 0, 1)  # texture 0 at level 1: the means of 2 x 2 pixels
    assert torch.allclose(level1, torch.nn.functional.avg_pool2d(a[None], 2)[0])


def test_texture_kinds_name_stand_ins_procedural_and_everything_else_a_photograph():
    from rgsiam.data.textures import PHOTOS, STAND_IN, texture_kinds

    kinds = texture_kinds({"brick": STAND_IN, "grass": "/site-packages/skimage/data/grass.png"})
    assert kinds == {n: "procedural" if n == "brick" else "photo" for n in PHOTOS}
    assert texture_kinds(None) == {n: "photo" for n in PHOTOS}  # a scene.json without the record


def _zq(deg):  # a rotation by deg about z, (4,)
    from rgsiam.geometry import axis_angle_to_quat

    return axis_angle_to_quat(torch.tensor([0.0, 0.0, np.radians(deg)]))


def test_retrieval_stats_count_orientation_and_take_torch_s_lower_median():
    """Test frame a has a training frame 0.1 m and 10 deg away (covered) and looks like one 60 deg off (far);
    test frame b has one 0.1 m but 30 deg away: not covered. Of two test frames torch's median is the lower
    one (data/README.md); the extent spans every frame."""
    from rgsiam.data.synthetic import _retrieval_stats

    e = torch.eye(4)
    thumbs = torch.stack([e[1], e[0], e[2], e[0], e[2]])  # training A1, A2, B1; test a (like A2), b (like B1)
    x = torch.tensor([[0.1, 0, 0], [0.0, 0, 0], [3.1, 0, 0], [0.0, 0, 0], [3.2, 0, 0]])
    q = torch.stack([_zq(10), _zq(60), _zq(30), _zq(0), _zq(0)])
    st = _retrieval_stats(thumbs, x, q, ["train"] * 3 + ["test"] * 2, "indoor")
    assert (st["covered_share"], st["aliased_share"]) == (0.5, 1.0)
    assert (st["retrieval_median_pos_m"], st["retrieval_median_rot_deg"]) == (0.0, 30.0)  # of 0, 0.1 m; 60, 30 deg
    assert st["mean_pose_median_pos_m"] == 1.067 and st["spatial_extent_m"] == [3.2, 0.0, 0.0]


def test_retrieval_stats_match_thumbnails_by_pattern_not_brightness_or_contrast():
    # the test thumbnail is training frame 0's pattern 100 brighter; frame 1 is flat and frame 2 a stronger
    # other pattern, both 5 m away: zero-mean, unit-norm thumbnails retrieve frame 0, 0.1 m away
    from rgsiam.data.synthetic import _retrieval_stats

    p = torch.tensor([0.0, 0, 0, 1])
    thumbs = torch.stack([p, torch.full((4,), 100.0), torch.tensor([0.0, 0, 10, 10]), p + 100])
    x = torch.tensor([[0.1, 0, 0], [5.0, 0, 0], [5.0, 0, 0], [0.0, 0, 0]])
    st = _retrieval_stats(thumbs, x, torch.tensor([[1.0, 0, 0, 0]] * 4), ["train"] * 3 + ["test"], "indoor")
    assert (st["retrieval_median_pos_m"], st["aliased_share"]) == (0.1, 0.0)


def test_retrieval_stats_outdoors_use_the_street_s_distances():
    # a test frame 2 m from a training frame, looking like another 8 m away: covered (3 m) and not aliased
    # (10 m) outdoors; indoors (0.3 m) it is not covered at all
    from rgsiam.data.synthetic import _retrieval_stats

    e = torch.eye(4)
    args = (torch.stack([e[0], e[1], e[1]]), torch.tensor([[2.0, 0, 0], [8.0, 0, 0], [0.0, 0, 0]]),
            torch.tensor([[1.0, 0, 0, 0]] * 3), ["train", "train", "test"])
    outdoor, indoor = _retrieval_stats(*args, "outdoor"), _retrieval_stats(*args, "indoor")
    assert (outdoor["covered_share"], outdoor["aliased_share"]) == (1.0, 0.0)
    assert (indoor["covered_share"], indoor["aliased_share"]) == (0.0, None)


def test_the_retrieval_thumbnails_are_16_wide_and_12_high(tmp_path):
    from rgsiam.data import synthetic
    from rgsiam.data.base import read_image

    sc = SyntheticScene("indoor", "tiny", **SMALL, texture_size=32)  # 32 x 24 pixels: a thumbnail cell is 2 x 2
    C, ypr = sc.trajectories()[0]
    _, (small, _, _, _) = synthetic._write_sequence(sc, tmp_path, 1, C, ypr, "train")
    imgs = torch.stack([read_image(tmp_path / f"seq-01/frame-{i:06d}.color.png")
                        for i in range(SMALL["frames"])]).float()  # (6, 3, 24, 32)
    want = imgs.reshape(-1, 3, 12, 2, 16, 2).mean((3, 5)).flatten(1)
    assert small.shape == (SMALL["frames"], 576) and torch.allclose(small, want, atol=1e-4)


def test_intrinsics_centre_the_principal_point_and_outdoors_use_a_phone_s_focal():
    k = SyntheticScene("outdoor", "tiny").intrinsics  # 80 x 45
    assert (k["fx"], k["fy"]) == (pytest.approx(0.87 * 80), pytest.approx(0.87 * 80))
    assert (k["cx"], k["cy"]) == (40.0, 22.5)
    k = SyntheticScene("indoor", "tiny").intrinsics  # 80 x 60
    assert (k["fy"], k["cy"]) == (pytest.approx(585 * 80 / 640), 30.0)


def test_ranges_accept_their_closed_edges_and_bad_splits_or_sizes_are_refused():
    # shares may be 1, a [low, high] range one value, and only the floor's sides bound the wall margin
    SyntheticScene("indoor", "tiny", blur_prob=1.0, blur_exposure=1.0, look_height=[1.0, 1.0], wall_margin=1.3)
    for tests in ([0], [4]):  # the tiny scene has sequences 1..3
        with pytest.raises(ValueError, match="test_sequences .* must be distinct sequence numbers"):
            SyntheticScene("indoor", "tiny", test_sequences=tests)
    with pytest.raises(ValueError, match="unknown scene kind/size 'indoor'/'huge'"):
        SyntheticScene("indoor", "huge")


def test_a_scene_json_of_another_version_kind_seed_aliasing_or_parameters_is_not_valid(tmp_path):
    sc = SyntheticScene("indoor", "tiny", **SMALL, texture_size=32)
    path = sc.ensure(tmp_path)
    meta = json.loads((path / "scene.json").read_text())
    for key, value in (("version", meta["version"] + 1), ("kind", "outdoor"), ("seed", 1), ("aliasing", "high"),
                       ("params", dict(meta["params"], noise=0.5))):
        (path / "scene.json").write_text(json.dumps(dict(meta, **{key: value})))
        assert not sc.is_valid(path), key
    (path / "scene.json").write_text(json.dumps(meta))
    assert sc.is_valid(path)


def test_rgsiam_data_may_start_with_a_tilde(tmp_path, monkeypatch):
    from rgsiam.data.synthetic import default_root

    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("RGSIAM_DATA", "~/scenes")
    assert default_root() == tmp_path / "scenes"
