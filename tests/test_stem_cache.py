"""Training on cached frozen-stem features (``Config.stem_crops``): batches, step, fit, resume, errors.

The tiny scene (32-pixel crops of 36) trains on sequence 1 and validates on 2.
"""

import pytest
import torch

from rgsiam import build, train
from rgsiam.config import Config
from rgsiam.data import PairDataset
from rgsiam.features import CropFeatureCache, FrozenStem, cached_pair_batch, crop_images, pair_forward
from rgsiam.features import resized_bank
from rgsiam.losses import RGSiamLoss
from rgsiam.model import SiameseNet
from rgsiam.runtime import resolve_amp
from rgsiam.step import TrainStep


def tiny(**kw):
    kw.setdefault("device", "cpu")
    return Config.preset("tiny", **kw)


@pytest.fixture(scope="module")
def cached():
    """The tiny training part, a pair dataset over it (with negatives), a model with 2 frozen blocks and a
    float32 cache of 3 crops per image."""
    cfg = tiny()
    splits = build.build_splits(cfg)
    torch.manual_seed(0)
    model = SiameseNet(backbone="compact", hidden=32, dropout=0.0)
    stem = FrozenStem(model.backbone, 2)
    cache = CropFeatureCache(splits.train, stem, crops=3, size=cfg.image_size, resize=cfg.resize, seed=5,
                             dtype=torch.float32)
    pairs = PairDataset(splits.train, strategy="random", seed=1, with_negative=True)
    return splits.train, pairs, model, stem, cache


def test_cached_batches_carry_the_pair_datasets_labels(cached):
    train_part, pairs, _, _, cache = cached
    idx = torch.tensor([3, 0, 7, 3])
    torch.manual_seed(1)
    b = cached_pair_batch(cache, pairs, idx)
    for j, i in enumerate(idx.tolist()):
        item = pairs[i]
        for k in ("x", "q", "x_ref", "q_ref", "x_rel", "q_rel", "x_neg", "q_neg"):
            torch.testing.assert_close(b[k][j], item[k], rtol=0, atol=1e-6, msg=k)
        for k in ("index", "ref_index", "neg_index", "seq", "frame"):
            assert int(b[k][j]) == int(item[k]), k
    # each feature is one of the image's cached crops, drawn independently for the current and the reference
    for key, rows in (("feat", idx), ("feat_ref", b["ref_index"]), ("feat_neg", b["neg_index"])):
        assert b[key].shape == (4, *cache.feats.shape[2:]) and b[key].dtype == torch.float32
        for j, i in enumerate(rows.tolist()):
            assert any(torch.equal(b[key][j], cache.feats[i, k]) for k in range(cache.crops)), (key, j)
    torch.manual_seed(1)
    again = cached_pair_batch(cache, pairs, idx)
    assert all(torch.equal(again[k], b[k]) for k in b)  # the crops come from torch's default generator
    # every cached crop gets drawn, and the current and reference crops are drawn independently
    many = cached_pair_batch(cache, pairs, torch.zeros(300, dtype=torch.long))
    r = int(pairs.ref_index[0])
    def crop_of(f, i):
        return next(k for k in range(cache.crops) if torch.equal(f, cache.feats[i, k]))

    k_cur, k_ref = [crop_of(f, 0) for f in many["feat"]], [crop_of(f, r) for f in many["feat_ref"]]
    assert set(k_cur) == set(k_ref) == set(range(cache.crops))
    assert 0.15 < sum(a == b for a, b in zip(k_cur, k_ref)) / 300 < 0.55  # about 1/3 if independent
    with pytest.raises(ValueError, match="build both on one dataset"):
        cached_pair_batch(cache, PairDataset(train_part.base), idx)


def test_a_cached_step_is_the_step_on_the_crops_it_cached(cached):
    """The loss (MDLoss and the triplet variant) of a batch of cached features equals the loss of the same
    crops through the whole model, and so do its gradients."""
    train_part, pairs, model, stem, cache = cached
    bank = resized_bank(train_part, 36)
    idx = torch.tensor([1, 4, 6])
    torch.manual_seed(2)
    b = cached_pair_batch(cache, pairs, idx)

    def which(key, rows):  # the cached crop each feature came from
        return torch.tensor([next(k for k in range(cache.crops) if torch.equal(b[key][j], cache.feats[i, k]))
                             for j, i in enumerate(rows.tolist())])

    images = {}
    for key, img_key, rows in (("feat", "image", idx), ("feat_ref", "image_ref", b["ref_index"]),
                               ("feat_neg", "image_neg", b["neg_index"])):
        k = which(key, rows)
        images[img_key] = crop_images(bank, rows, cache.top[rows, k], cache.left[rows, k], 32)
    model.eval()  # BatchNorm with running statistics: both paths see the same normalisation
    for metric in ("md", "triplet"):
        loss = RGSiamLoss(metric=metric, alpha=100.0)
        grads = []
        labels = {k: v for k, v in b.items() if not k.startswith("feat")}
        for batch in (b, {**labels, **images}):
            model.zero_grad()
            total, parts = TrainStep(model, loss, stem=stem)(batch)
            total.backward()
            grads.append((total.detach(), [p.grad.clone() for p in model.parameters() if p.requires_grad]))
        torch.testing.assert_close(grads[0][0], grads[1][0], rtol=1e-5, atol=1e-6)
        assert len(grads[0][1]) > len(list(model.gpru.parameters()))  # the trunk and the RPRU too
        for g0, g1 in zip(grads[0][1], grads[1][1]):
            assert g0.abs().sum() > 0  # every trainable tensor gets a gradient
            torch.testing.assert_close(g0, g1, rtol=1e-4, atol=1e-6)
    with pytest.raises(ValueError, match="needs TrainStep"):
        TrainStep(model, RGSiamLoss())(b)


def test_pair_forward_with_a_negative_matches_the_model():
    torch.manual_seed(0)
    model = SiameseNet(backbone="compact", hidden=32).eval()
    stem = FrozenStem(model.backbone, 1)
    a, b, c = (torch.randn(2, 3, 32, 32) for _ in range(3))
    want, got = model(a, b, c), pair_forward(model, stem, stem.stem(a), stem.stem(b), stem.stem(c))
    for w, g in zip((want.neg.x, want.neg.q, want.neg.feat, want.x_rel), (got.neg.x, got.neg.q, got.neg.feat,
                                                                          got.x_rel)):
        torch.testing.assert_close(g, w, rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="same shape"):
        pair_forward(model, stem, stem.stem(a), stem.stem(b), stem.stem(c[:1]))
    other = SiameseNet(backbone="compact", hidden=32).eval()
    with pytest.raises(ValueError, match="this model's own backbone"):
        pair_forward(other, stem, stem.stem(a), stem.stem(b))


@pytest.mark.parametrize("bf16, progress", [(False, False), (True, False), (False, True)])
def test_fit_builds_the_cache_under_the_runs_resolved_autocast(monkeypatch, bf16, progress):
    """Whatever ``Config.amp`` resolves to on this machine (forced here both ways), the cache gets it; and a
    progress bar when fit shows one."""

    class Built(Exception):
        pass

    def spy(cfg_, stem, part, **kw):
        raise Built(kw)

    monkeypatch.setattr(train, "resolve_amp", lambda amp, device: bf16)
    monkeypatch.setattr(train, "build_crop_cache", spy)
    with pytest.raises(Built) as e:
        train.fit(tiny(epochs=1, pretrained=True, freeze_blocks=2, stem_crops=2), progress=progress)
    assert e.value.args[0] == {"amp": bf16, "progress": progress}


def test_fit_with_stem_crops_trains_from_the_cache_only(monkeypatch):
    """No training image is loaded after the cache is built, the frozen blocks stay as shipped, the run is
    deterministic, and its loss falls."""
    cfg = tiny(epochs=3, eval_every=1, pretrained=True, freeze_blocks=2, stem_crops=4)
    shipped = SiameseNet(backbone="compact", pretrained=True).backbone.features.state_dict()
    built = []
    real = build.build_crop_cache

    def spy(cfg_, stem, part, **kw):
        assert kw == {"amp": resolve_amp(cfg.amp, torch.device("cpu")), "progress": False}  # the run's autocast
        cache = real(cfg_, stem, part, **kw)
        built.append(cache)
        monkeypatch.setattr(PairDataset, "__getitem__", lambda *a: pytest.fail("a training image was loaded"))
        return cache

    monkeypatch.setattr(train, "build_crop_cache", spy)
    r = train.fit(cfg, progress=False)
    monkeypatch.undo()
    assert len(built) == 1 and built[0].crops == 4 and len(built[0]) == len(r["splits"].train)
    after = r["model"].backbone.features.state_dict()
    assert all(torch.equal(shipped[k], after[k]) for k in shipped if int(k.split(".")[0]) < 6)
    assert any(not torch.equal(shipped[k], after[k]) for k in shipped if int(k.split(".")[0]) >= 6)
    again = train.fit(cfg, progress=False)
    steps = [(s["step"], s["total"]) for s in r["history"]["steps"]]
    assert steps == [(s["step"], s["total"]) for s in again["history"]["steps"]]
    assert steps[-1][1] < steps[0][1]
    assert r["metrics"]["val"]["median_pos"] == again["metrics"]["val"]["median_pos"]
    plain = train.fit(cfg.replace(stem_crops=0), progress=False)
    assert [s["total"] for s in plain["history"]["steps"]] != [t for _, t in steps]


def test_resume_with_stem_crops_reproduces_the_uninterrupted_run(tmp_path):
    cfg = tiny(epochs=3, eval_every=1, pretrained=True, freeze_blocks=1, stem_crops=2, pairs="random")
    full = train.fit(cfg, out_dir=tmp_path / "full", progress=False)
    assert full["metrics"]["steps"] >= 6
    train.fit(cfg.replace(max_steps=4), out_dir=tmp_path / "cut", progress=False)
    resumed = train.fit(cfg, out_dir=tmp_path / "cut", resume=True, progress=False)
    a = [(s["step"], s["lr"], s["total"]) for s in full["history"]["steps"]]
    assert a == [(s["step"], s["lr"], s["total"]) for s in resumed["history"]["steps"]]
    for (k, v), w in zip(full["model"].state_dict().items(), resumed["model"].state_dict().values()):
        assert torch.equal(v, w), k
    with pytest.raises(train.CheckpointError, match="stem_crops"):
        train.fit(cfg.replace(stem_crops=3), out_dir=tmp_path / "cut", resume=True, progress=False)


@pytest.mark.parametrize("bad, message", [
    ({"stem_crops": 4}, "needs freeze_blocks >= 1"),
    ({"stem_crops": -1, "freeze_blocks": 1}, "stem_crops must be >= 0"),
    ({"stem_crops": 4, "freeze_blocks": 2, "jitter": 0.2}, "use jitter=0"),
])
def test_stem_crops_refuses_what_it_cannot_cache(bad, message):
    with pytest.raises(ValueError, match=message):
        tiny(**bad)


def test_the_cli_passes_stem_crops():
    from rgsiam.arguments import build_parser
    from rgsiam.cli import config_from_args

    a = build_parser().parse_args(["train", "--preset", "tiny", "--freeze-blocks", "2", "--stem-crops", "6"])
    cfg = config_from_args(a)
    assert cfg.freeze_blocks == 2 and cfg.stem_crops == 6


def test_crop_images_is_the_slice_of_each_crop_and_refuses_crops_outside_the_images():
    bank = torch.randint(0, 256, (5, 3, 12, 16), dtype=torch.uint8)
    idx, top, left = torch.tensor([4, 0, 4, 2]), torch.tensor([0, 4, 2, 1]), torch.tensor([8, 0, 3, 5])
    img = crop_images(bank, idx, top, left, 8)
    mean, std = torch.tensor([0.485, 0.456, 0.406]).view(3, 1, 1), torch.tensor([0.229, 0.224, 0.225]).view(3, 1, 1)
    for j in range(4):
        i, t, c = int(idx[j]), int(top[j]), int(left[j])
        assert torch.equal(img[j], (bank[i, :, t:t + 8, c:c + 8].float() / 255.0 - mean) / std)
    assert crop_images(bank, idx[:0], top[:0], left[:0], 8).shape == (0, 3, 8, 8)
    for t, c in ((5, 0), (0, 9), (-1, 0)):
        with pytest.raises(ValueError, match="1 of 1 crops of 8 px leave the 12x16 images"):
            crop_images(bank, torch.tensor([0]), torch.tensor([t]), torch.tensor([c]), 8)
    with pytest.raises(ValueError, match="2 of 4 crops .* the first at row 5, column 0"):
        crop_images(bank, idx, torch.tensor([0, 5, 2, 0]), torch.tensor([0, 0, 3, 9]), 8)


def test_the_cache_runs_the_stem_under_the_runs_autocast(cached):
    """``amp=True``: the features are the stem's output under bf16 autocast (what the uncached step computes),
    not the float32 one."""
    train_part, _, model, stem, _ = cached
    kw = dict(crops=2, size=32, resize=36, seed=3, dtype=torch.float32)
    plain, bf16 = CropFeatureCache(train_part, stem, **kw), CropFeatureCache(train_part, stem, amp=True, **kw)
    bank = resized_bank(train_part, 36)
    rows = torch.arange(len(bank))
    img = crop_images(bank, rows, bf16.top[:, 1], bf16.left[:, 1], 32)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        want = stem.stem(img).float()
    assert torch.equal(bf16.feats[:, 1], want)
    assert not torch.allclose(plain.feats, bf16.feats, rtol=0, atol=1e-4)
    torch.testing.assert_close(plain.feats, bf16.feats, rtol=0.05, atol=0.05)
