"""Pretraining family, pretraining, the shipped weights and their checksum, frozen stem and feature cache."""

import json
import os
import pickle
import shlex
import shutil

import numpy as np
import pytest
import torch

from rgsiam import weights as W
from rgsiam.data import SyntheticScene
from rgsiam.data.family import FamilyScene, family
from rgsiam.features import CropFeatureCache, FrozenStem, crop_images, pair_forward, resized_bank
from rgsiam.model import CompactCNN, SiameseNet
from rgsiam.pretrain import FamilyBank, build_parser, pretrain, same_weights, save_weights

SMALL = dict(width=48, height=36, frames=6, sequences=2, texture_size=64)  # as conftest's small_family


def test_family_members_are_deterministic_and_distinct(small_family, tmp_path):
    root, (indoor, outdoor) = small_family
    again = FamilyScene("indoor", 0, **SMALL).ensure(tmp_path)
    a, b = root / indoor.name / "seq-01", again / "seq-01"
    assert sorted(p.name for p in a.iterdir()) == sorted(p.name for p in b.iterdir())
    assert all((a / p.name).read_bytes() == (b / p.name).read_bytes() for p in a.iterdir())
    # other members and the evaluation scenes have other layouts and other camera paths
    other = FamilyScene("indoor", 1, **SMALL)
    (C0, _), (C1, _) = indoor.trajectories()[0], other.trajectories()[0]
    assert indoor._world[0].lo.shape != other._world[0].lo.shape or not torch.equal(indoor._world[0].lo, other._world[0].lo)
    ev = SyntheticScene("indoor", "cpu", **SMALL, test_sequences=[2])
    (Ce, _) = ev.trajectories()[0]
    assert not np.allclose(C0, Ce) and not np.allclose(C0, C1)
    assert not torch.equal(indoor._world[0].lo[:2], ev._world[0].lo[:2])
    ev_boxes = {tuple(lo) + tuple(hi) for lo, hi in zip(ev._world[0].lo[1:].tolist(), ev._world[0].hi[1:].tolist())}
    fam_boxes = {tuple(lo) + tuple(hi) for lo, hi in zip(indoor._world[0].lo[1:].tolist(),
                                                         indoor._world[0].hi[1:].tolist())}
    assert not ev_boxes & fam_boxes  # no table, furniture or poster of the evaluation room, at any index
    assert indoor.name.startswith("family-indoor-000-") and outdoor.name.startswith("family-outdoor-001-")
    assert json.loads((root / indoor.name / "scene.json").read_text())["generator"] == "rgsiam.data.family"
    assert len(family(3, 1)) == 4
    with pytest.raises(ValueError, match="index"):
        FamilyScene("indoor", -1)
    with pytest.raises(ValueError, match="draws its own size"):
        FamilyScene("indoor", 0, room=[5.0, 4.0, 3.0])  # would change the name, not the room


def test_pretrain_two_steps_bit_identical(small_family):
    root, members = small_family
    torch.set_num_threads(1)
    data = FamilyBank(members, resize=36, root=root)
    runs = [pretrain(data=data, steps=2, batch_size=8, image_size=32, resize=36, progress=False) for _ in range(2)]
    a, b = (r["state_dict"] for r in runs)
    assert a.keys() == CompactCNN().state_dict().keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert runs[0]["losses"] == runs[1]["losses"] and len(runs[0]["losses"]) == 2
    moved = pretrain(data=data, steps=2, batch_size=8, image_size=32, resize=36, progress=False, seed=1)
    assert not torch.equal(moved["state_dict"]["features.0.weight"], a["features.0.weight"])
    rel = pretrain(data=data, steps=2, batch_size=8, image_size=32, resize=36, progress=False, objective="relative")
    assert np.isfinite(rel["losses"]).all()
    with pytest.raises(FloatingPointError, match=r"pretraining loss became .* at step \d+; a smaller --lr"):
        pretrain(data=data, steps=20, batch_size=8, image_size=32, resize=36, progress=False, lr=1e12)


# The sha256 of the weights every committed cpu/tiny number was trained from: a replaced file (even a
# self-consistent .pt/.json pair written by `pretrain --force`) fails here, on purpose.
SHIPPED_SHA256 = "31225845dcfd2c976f08ad61d06554d3b7548892085bff183dba154cc7d060d0"


def test_shipped_weights_checksum_and_recipe(tmp_path):
    path = W.shipped_path("compact")
    meta = json.loads(path.with_suffix(".json").read_text())
    assert W.sha256_of(path) == meta["sha256"] == SHIPPED_SHA256
    assert path.stat().st_size <= 8 * 2**20
    assert set(W.load_shipped("compact")) == set(CompactCNN().state_dict())
    # the recipe is a pretrain command whose settings are the recorded ones
    argv = shlex.split(meta["recipe"])
    assert argv[:4] == ["python", "-m", "rgsiam", "pretrain"]
    a = build_parser().parse_args(argv[4:])
    assert (a.steps, a.batch_size, a.lr, a.seed, a.objective, a.threads) == (
        meta["steps"], meta["batch_size"], meta["lr"], meta["seed"], meta["objective"], meta["threads"])
    assert [m.name for m in family(a.indoor, a.outdoor)] == meta["members"]
    assert W.load_shipped("compact")["features.1.num_batches_tracked"] == meta["steps"]
    written = json.loads(save_weights(dict(state_dict={}, losses=[1.0], objective="pose", steps=1, batch_size=2,
                                           lr=1e-3, seed=0, members=[], seconds=0.0, weight_decay=1e-5,
                                           image_size=64, resize=72, beta=1.0, max_gap=10),
                                      tmp_path / "w.pt", "r").with_suffix(".json").read_text())
    assert set(written) <= set(meta), set(written) - set(meta)  # the shipped record has every field pretrain writes


def test_atomic_torch_save_writes_the_bytes_of_a_plain_save(tmp_path):
    from rgsiam.checkpoint import atomic_torch_save

    state = CompactCNN().state_dict()
    torch.save(state, tmp_path / "plain.pt")
    (tmp_path / "atomic").mkdir()
    atomic_torch_save(state, tmp_path / "atomic" / "plain.pt")  # torch names the archive inside after the file
    assert (tmp_path / "atomic" / "plain.pt").read_bytes() == (tmp_path / "plain.pt").read_bytes()
    assert [p.name for p in (tmp_path / "atomic").iterdir()] == ["plain.pt"]  # no temporary left behind
    shipped = W.shipped_path("compact")
    atomic_torch_save(W.load_shipped("compact"), tmp_path / shipped.name)
    assert W.sha256_of(tmp_path / shipped.name) == SHIPPED_SHA256  # the recipe can reproduce the checksum


def test_pretrained_compact_loads_exactly_the_shipped_tensors():
    state = W.load_shipped("compact")
    net = SiameseNet(backbone="compact", pretrained=True)
    got = net.backbone.state_dict()
    assert got.keys() == state.keys() and all(torch.equal(got[k], state[k]) for k in state)
    fresh = SiameseNet(backbone="compact", pretrained=False).backbone.state_dict()
    assert not torch.equal(fresh["features.0.weight"], state["features.0.weight"])


def test_corrupted_weights_give_a_clear_error(tmp_path, monkeypatch):
    src = W.shipped_path("compact")
    for ext in (".pt", ".json"):
        shutil.copy(src.with_suffix(ext), tmp_path / f"compact_pretrained{ext}")
    bad = tmp_path / "compact_pretrained.pt"
    data = bytearray(bad.read_bytes())
    data[len(data) // 2] ^= 0xFF
    bad.write_bytes(bytes(data))
    with pytest.raises(W.WeightsChecksumError, match="corrupt or was replaced"):
        W.load_shipped(path=bad)
    monkeypatch.setattr(W, "HERE", tmp_path)
    with pytest.raises(W.WeightsChecksumError, match="sha256"):
        SiameseNet(backbone="compact", pretrained=True)
    (tmp_path / "compact_pretrained.json").unlink()
    with pytest.raises(W.WeightsChecksumError, match="cannot read the checksum"):
        W.load_shipped(path=bad)


def test_shipped_path_refuses_an_unshipped_backbone_and_names_the_recipe_of_a_missing_file(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match=r"no shipped weights for backbone 'resnet18'; shipped: \['compact'\]"):
        W.load_shipped("resnet18")
    monkeypatch.setattr(W, "HERE", tmp_path)  # an install without the file
    with pytest.raises(FileNotFoundError, match="are missing; recreate them with `python -m rgsiam pretrain"):
        W.load_shipped("compact")


def test_load_shipped_compares_the_whole_checksum_of_a_readable_record(tmp_path):
    src = W.shipped_path("compact")
    path = tmp_path / "w.pt"
    shutil.copy(src, path)
    sha = W.sha256_of(src)
    unreadable = ("{not json", '{"recipe": "r"}', "[]", "null", '{"sha256": 5}')  # the last three: TypeErrors
    for record, message in ([(r, "cannot read the checksum") for r in unreadable]
                            + [(json.dumps({"sha256": sha[:16] + "0" * 48}), "corrupt or was replaced")]):
        path.with_suffix(".json").write_text(record)
        with pytest.raises(W.WeightsChecksumError, match=message):
            W.load_shipped(path=path)


def test_load_shipped_checks_before_it_unpickles_and_unpickles_tensors_only(tmp_path):
    data = W.shipped_path("compact").read_bytes()
    cut = tmp_path / "cut.pt"
    cut.write_bytes(data[:len(data) // 2])  # truncated: a checksum error, not torch's
    cut.with_suffix(".json").write_text(json.dumps({"sha256": W.sha256_of(W.shipped_path("compact"))}))
    with pytest.raises(W.WeightsChecksumError, match="corrupt or was replaced"):
        W.load_shipped(path=cut)
    code = tmp_path / "code.pt"
    torch.save(torch.nn.Linear(2, 2), code)  # a pickled module whose record matches: still refused
    code.with_suffix(".json").write_text(json.dumps({"sha256": W.sha256_of(code)}))
    with pytest.raises(pickle.UnpicklingError, match="Weights only load failed"):
        W.load_shipped(path=code)


def test_save_weights_round_trip(tmp_path):
    res = dict(state_dict=CompactCNN().state_dict(), losses=[1.0, 0.5], objective="pose", steps=2, batch_size=8,
               lr=1e-3, seed=0, members=["m"], seconds=0.1, weight_decay=1e-5, image_size=64, resize=72, beta=1.0,
               max_gap=10)
    path = save_weights(res, tmp_path / "w.pt", "python -m rgsiam pretrain --steps 2")
    state = W.load_shipped(path=path)
    assert all(torch.equal(state[k], res["state_dict"][k]) for k in state)
    meta = json.loads((tmp_path / "w.json").read_text())
    assert {k: meta[k] for k in ("image_size", "resize", "beta", "weight_decay", "max_gap")} == dict(
        image_size=64, resize=72, beta=1.0, weight_decay=1e-5, max_gap=10)
    assert meta["family_version"] >= 1 and set(meta["render_version"]) == {"indoor", "outdoor"}
    assert meta["photographs"] in ("bundled files", "procedural stand-ins", "some bundled, some stand-ins")
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "w.json").stat().st_mode & 0o777 == 0o666 & ~umask  # as readable as the .pt
    other = tmp_path / "sub" / "v.pt"
    other.parent.mkdir()
    torch.save(res["state_dict"], other)
    assert same_weights(path, other) and W.sha256_of(path) != W.sha256_of(other)  # another name, other bytes
    changed = dict(res["state_dict"], **{"features.0.weight": res["state_dict"]["features.0.weight"] + 1})
    torch.save(changed, other)
    assert not same_weights(path, other)


def _pretrain_cli(argv, capsys):
    from rgsiam.cli import main

    code = main(["pretrain", "--no-progress", *argv])
    return code, capsys.readouterr().err.strip()


def test_pretrain_refuses_bad_outputs_and_settings_before_rendering(tmp_path, monkeypatch, capsys):
    import rgsiam.pretrain as P

    monkeypatch.setattr(P, "FamilyBank", lambda *a, **k: pytest.fail("rendered before checking the arguments"))
    (tmp_path / "keep.json").write_text("{}")
    (tmp_path / "afile").write_text("")
    (tmp_path / "adir").mkdir()
    cases = [(["--out", str(tmp_path / "w.json")], "cannot end in .json"),
             (["--out", str(tmp_path / "keep")], "keep.json exists"),  # its checksum record would go there
             (["--out", str(tmp_path / "adir"), "--force"], "is a folder"),
             (["--out", str(tmp_path / "afile" / "w.pt")], "afile is a file"),
             (["--out", str(tmp_path / "w.pt"), "--root", str(tmp_path / "afile")], "is a file, not a folder"),
             (["--out", str(tmp_path / "w.pt"), "--lr", "-1"], "finite lr > 0"),
             (["--out", str(tmp_path / "w.pt"), "--lr", "nan"], "finite lr > 0"),
             (["--out", str(tmp_path / "w.pt"), "--seed", str(2**64)], "seed must be")]
    for argv, message in cases:
        code, err = _pretrain_cli(argv, capsys)
        assert code == 2 and err.startswith("rgsiam pretrain: error:") and message in err, (argv, err)
        assert len(err.splitlines()) == 1
    assert (tmp_path / "keep.json").read_text() == "{}"
    with pytest.raises(SystemExit) as e:
        _pretrain_cli(["--threads", "0"], capsys)
    assert e.value.code == 2


def test_pretrain_recipe_is_shell_quoted(small_family, tmp_path, capsys):
    root, members = small_family
    import rgsiam.pretrain as P

    out = tmp_path / "my dir" / "w.pt"
    argv = ["--steps", "1", "--batch-size", "4", "--indoor", "1", "--outdoor", "0", "--root", str(root),
            "--out", str(out), "--no-progress"]
    real = P.pretrain
    P.pretrain = lambda members, **k: real(members=[FamilyScene("indoor", 0, **SMALL)], **dict(k, image_size=32,
                                                                                            resize=36))
    try:
        assert P.main(argv) == out
    finally:
        P.pretrain = real
    recipe = json.loads(out.with_suffix(".json").read_text())["recipe"]
    assert shlex.split(recipe)[4:] == argv


def test_frozen_stem_and_pair_forward_match_the_model():
    torch.manual_seed(0)
    model = SiameseNet(backbone="compact", hidden=32)
    stem = FrozenStem(model.backbone, 2)
    assert all(not p.requires_grad for p in model.backbone.features[:6].parameters())
    assert all(p.requires_grad for p in model.backbone.features[6:].parameters())
    stem.train(model)
    assert model.training and not model.backbone.features[1].training and model.backbone.features[7].training
    model.eval()
    a, b = torch.randn(3, 3, 32, 32), torch.randn(3, 3, 32, 32)
    want, got = model(a, b), pair_forward(model, stem, stem.stem(a), stem.stem(b))
    for w, g in zip((want.cur.x, want.ref.q, want.cur.feat, want.x_rel, want.q_rel),
                    (got.cur.x, got.ref.q, got.cur.feat, got.x_rel, got.q_rel)):
        torch.testing.assert_close(g, w, rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="n_blocks"):
        FrozenStem(model.backbone, 5)


def test_crop_feature_cache_holds_the_stem_output_of_its_crops(small_family):
    root, members = small_family
    ds = members[0].dataset("train", root=root)
    torch.manual_seed(0)
    net = CompactCNN()
    stem = FrozenStem(net, 1)
    cache = CropFeatureCache(ds, stem, crops=3, size=32, resize=36, seed=4, dtype=torch.float32)
    bank = resized_bank(ds, 36)
    assert bank.shape == (len(ds), 3, 36, 48) and cache.feats.shape == (len(ds), 3, 32, 16, 16)
    i, k = 2, 1
    top, left = int(cache.top[i, k]), int(cache.left[i, k])
    img = crop_images(bank, torch.tensor([i]), torch.tensor([top]), torch.tensor([left]), 32)
    mean, std = torch.tensor([0.485, 0.456, 0.406]).view(3, 1, 1), torch.tensor([0.229, 0.224, 0.225]).view(3, 1, 1)
    by_hand = (bank[i, :, top:top + 32, left:left + 32].float() / 255 - mean) / std
    torch.testing.assert_close(img[0], by_hand)
    torch.testing.assert_close(cache.feats[i, k], stem.stem(img)[0])
    g = torch.Generator().manual_seed(0)
    assert cache.sample(torch.tensor([0, 1]), g).shape == (2, 32, 16, 16)


def test_resized_bank_sizes_follow_torchvision_resize():
    from torchvision.transforms import v2

    class Images:
        def __init__(self, h, w):
            self.img = torch.rand(3, h, w)

        def __len__(self):
            return 1

        def image(self, i):
            return self.img

    for (h, w), resize in (((100, 150), 73), ((120, 161), 72), ((161, 120), 72), ((60, 80), 36), ((45, 80), 72)):
        want = v2.Resize(resize)(torch.zeros(3, h, w)).shape[1:]
        assert tuple(resized_bank(Images(h, w), resize).shape[2:]) == tuple(want), (h, w, resize)
