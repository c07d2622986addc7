"""Pairing rules of PairDataset (the paper's Reference Image Analysis) and the image transforms."""

import pytest
import torch

from rgsiam.data import PairDataset, paper_transforms, small_transforms
from rgsiam.data.transforms import IMAGENET_MEAN, IMAGENET_STD
from rgsiam.geometry import qnormalize, relative_pose
from rgsiam.plots import unnormalize


class FakeBase:
    """A pose dataset without images on disk: sequences of the given lengths, frames in shuffled file order."""

    def __init__(self, lengths=(4, 1, 3, 2), transform=None, same_image=False):
        self.seq, self.frame = [], []
        for s, n in enumerate(lengths, start=1):
            for f in range(n):
                self.seq.append(s)
                self.frame.append(10 * f)
        order = torch.randperm(len(self.seq), generator=torch.Generator().manual_seed(3)).tolist()
        self.seq = [self.seq[i] for i in order]
        self.frame = [self.frame[i] for i in order]
        g = torch.Generator().manual_seed(0)
        self.x = torch.randn(len(self.seq), 3, generator=g)
        self.q = qnormalize(torch.randn(len(self.seq), 4, generator=g)).abs()
        self.transform, self.same = transform, same_image

    def __len__(self):
        return len(self.seq)

    def __getitem__(self, i):
        img = torch.full((3, 40, 50), 0.5) if self.same else torch.full((3, 40, 50), i / len(self))
        if self.same:
            img[:, :, ::7] = 1.0
            img[:, ::5] = 0.0
        if self.transform is not None:
            img = self.transform(img)
        return dict(image=img, x=self.x[i], q=self.q[i], seq=self.seq[i], frame=self.frame[i], path=str(i), index=i)


def _pos(base, i):
    """(sequence, rank of the frame inside its sequence)."""
    same = [j for j in range(len(base)) if base.seq[j] == base.seq[i]]
    return base.seq[i], sorted(base.frame[j] for j in same).index(base.frame[i])


def test_next_pairs_follow_sequences():
    base = FakeBase()
    pd = PairDataset(base, "next")
    n_in = {s: base.seq.count(s) for s in set(base.seq)}
    for i, r in enumerate(pd.ref_index.tolist()):
        s, k = _pos(base, i)
        sr, kr = _pos(base, r)
        assert sr == s  # never crosses a sequence boundary
        if n_in[s] == 1:
            assert r == i
        elif k == n_in[s] - 1:
            assert kr == k - 1  # the last frame pairs with the one before it
        else:
            assert kr == k + 1


def test_random_pairs_are_a_derangement_redrawn_per_epoch():
    base = FakeBase((30, 20, 7))
    pd = PairDataset(base, "random", seed=5)
    refs = []
    for epoch in range(4):
        pd.set_epoch(epoch)
        r = pd.ref_index
        assert sorted(r.tolist()) == list(range(len(base)))  # no image is the reference of two images
        assert not (r == torch.arange(len(base))).any()  # no fixed points
        refs.append(r.clone())
    assert not torch.equal(refs[0], refs[1])
    pd2 = PairDataset(base, "random", seed=5)
    pd2.set_epoch(2)
    assert torch.equal(pd2.ref_index, refs[2])  # deterministic in (seed, epoch)
    with pytest.raises(ValueError, match="at least 2"):
        PairDataset(FakeBase((1,)), "random")
    with pytest.raises(ValueError, match="strategy"):
        PairDataset(base, "nearest")


def _expected_negative(base, i, r):
    """The negative of current frame ``i`` with reference ``r`` by the rule of ``negative_references``: of the
    frames in ``r``'s sequence other than ``r`` and ``i``, the nearest to ``r`` in frame order, the later one
    first at equal distance; ``r`` itself when there is none. Returns (index, which case applied)."""
    g = sorted((j for j in range(len(base)) if base.seq[j] == base.seq[r]), key=lambda j: base.frame[j])
    k = g.index(r)
    cands = sorted((m for m in range(len(g)) if m != k and g[m] != i), key=lambda m: (abs(m - k), m < k))
    if not cands:
        return r, "reference"
    m = cands[0]
    return g[m], {k + 1: "after", k - 1: "before"}.get(m, "outwards")


def test_negatives_in_short_sequences():
    """Sequences of 2 and 1 frames with "next" pairs: the 2-frame sequence's last frame takes the frame before
    it as reference, whose only neighbour is the current frame; the 1-frame sequence references itself. Both
    fall back to the reference."""
    base = FakeBase((3, 2, 1))
    pd = PairDataset(base, "next", with_negative=True)
    cases = set()
    for i in range(len(pd)):
        n, case = _expected_negative(base, i, int(pd.ref_index[i]))
        assert int(pd.neg_index[i]) == n and pd[i]["neg_index"] == n
        cases.add(case)
    assert cases == {"after", "before", "outwards", "reference"}


def test_references_of_tensors_equal_those_of_lists():
    """``seq`` and ``frame`` as tensors (0-d tensors hash by identity, so grouping them as they are would make
    every frame a sequence of its own, referencing itself) give the references and negatives of lists."""
    from rgsiam.data.pairs import negative_references, next_references

    base = FakeBase((30, 20, 7))
    seq_t, frame_t = torch.tensor(base.seq), torch.tensor(base.frame)
    ref = next_references(base.seq, base.frame)
    assert torch.equal(next_references(seq_t, frame_t), ref)
    assert not (ref == torch.arange(len(base))).any()
    for r in (ref, PairDataset(base, "random", seed=1).ref_index):
        neg = negative_references(r, base.seq, base.frame)
        assert torch.equal(negative_references(r, seq_t, frame_t), neg)
        assert [int(n) for n in neg] == [_expected_negative(base, i, int(r[i]))[0] for i in range(len(base))]


def test_next_references_are_found_once():
    """"next" pairs are fixed: a new epoch keeps the same tensors instead of searching the sequences again."""
    pd = PairDataset(FakeBase((30, 20, 7)), "next", with_negative=True)
    ref, neg = pd.ref_index, pd.neg_index
    pd.set_epoch(3)
    assert pd.epoch == 3 and pd.ref_index is ref and pd.neg_index is neg


@pytest.mark.parametrize("strategy", ["next", "random"])
def test_items_and_negatives(strategy):
    base = FakeBase((5, 4, 3))
    pd = PairDataset(base, strategy, with_negative=True)
    cases = set()
    for i in range(len(pd)):
        it = pd[i]
        r, n = it["ref_index"], it["neg_index"]
        assert it["index"] == i and r == int(pd.ref_index[i])
        x_rel, q_rel = relative_pose(base.x[i], base.q[i], base.x[r], base.q[r])
        assert torch.allclose(it["x_rel"], x_rel) and torch.allclose(it["q_rel"], q_rel)
        assert torch.allclose(it["x_rel"], base.x[i] - base.x[r])
        assert torch.equal(it["x_neg"], base.x[n]) and it["image_neg"].shape == it["image"].shape
        assert n != i and n != r and base.seq[n] == base.seq[r]
        want, case = _expected_negative(base, i, r)
        assert n == want, (i, r, case)
        cases.add(case)
    assert torch.equal(pd.x, base.x) and torch.equal(pd.q, base.q)
    if strategy == "next":  # r = i + 1: the frame after r; the last frame (r = i - 1, after r is i): the frame
        # before r; the second-to-last frame (r = the last, before r is i): two frames back, further outwards
        assert cases == {"after", "before", "outwards"}
    else:
        assert "after" in cases


def test_pair_images_are_cropped_independently():
    base = FakeBase((6,), transform=small_transforms(16, train=True), same_image=True)
    pd = PairDataset(base, "next")
    diffs = [not torch.equal(pd[i]["image"], pd[i]["image_ref"]) for i in range(6)]
    assert sum(diffs) >= 4


def test_paper_transforms_shapes_and_statistics():
    img = torch.rand(3, 480, 640)
    tr, te = paper_transforms(True), paper_transforms(False)
    assert tr(img).shape == (3, 224, 224) and te(img).shape == (3, 224, 224)
    assert torch.equal(te(img), te(img))  # centre crop is deterministic
    assert not torch.equal(tr(img), tr(img))  # random crop
    assert type(te(img)) is torch.Tensor and te(img).dtype == torch.float32
    flat = torch.ones(3, 300, 400) * torch.tensor([0.2, 0.5, 0.8])[:, None, None]
    out = te(flat)
    want = (torch.tensor([0.2, 0.5, 0.8]) - torch.tensor(IMAGENET_MEAN)) / torch.tensor(IMAGENET_STD)
    assert torch.allclose(out.mean((1, 2)), want, atol=1e-4) and out.std((1, 2)).max() < 1e-4
    assert torch.allclose(torch.from_numpy(unnormalize(out)).float(), flat[:, :224, :224].permute(1, 2, 0), atol=1e-5)
    u8 = (img * 255).to(torch.uint8)
    assert torch.allclose(te(u8), te(u8.float() / 255), atol=1e-5)  # uint8 input is scaled like float


def test_small_transforms():
    img = torch.rand(3, 120, 160)
    t = small_transforms(64, train=False)
    assert t(img).shape == (3, 64, 64)
    assert small_transforms(64, train=True, resize=64)(img).shape == (3, 64, 64)
    u = torch.rand(3, 120, 160) * 0 + 0.485
    assert small_transforms(32, False)(u)[0].abs().max() < 1e-5
    with pytest.raises(ValueError):
        small_transforms(64, True, resize=32)


def test_random_pairs_negatives_follow_each_epochs_references():
    from rgsiam.data import PairDataset

    class Base:
        seq = [1] * 5 + [2] * 4 + [3] * 3
        frame = list(range(5)) + list(range(4)) + list(range(3))
        x, q = torch.zeros(12, 3), torch.tensor([[1.0, 0, 0, 0]]).repeat(12, 1)

        def __len__(self):
            return 12

    b = Base()
    pd = PairDataset(b, "random", seed=0, with_negative=True)
    for epoch in range(4):
        pd.set_epoch(epoch)
        for i, (r, n) in enumerate(zip(pd.ref_index.tolist(), pd.neg_index.tolist())):
            assert b.seq[n] == b.seq[r] and n != r and n != i, (epoch, i, r, n)


def test_the_shorter_side_is_resized_and_the_centre_cropped():
    """A horizontal ramp 100 x 200 (value = column / 199): the shorter side goes to 40 and the width to 80 (the
    aspect kept, not squashed to 40 x 40); the test crop is the middle 32 of those 80 columns, i.e. the
    original's columns about 62-139 (values 0.31-0.70)."""
    ramp = torch.linspace(0, 1, 200).expand(3, 100, 200).contiguous()
    x = torch.from_numpy(unnormalize(small_transforms(32, train=False, resize=40)(ramp)))[..., 0]
    assert x[:, 0].mean().item() == pytest.approx(0.31, abs=0.02)
    assert x[:, -1].mean().item() == pytest.approx(0.70, abs=0.02)


def test_the_default_resize_is_the_papers_ratio_and_tiny_crops_are_refused():
    from torchvision.transforms import v2

    resize = [s for s in small_transforms(64, train=True).transforms if isinstance(s, v2.Resize)]
    assert [r.size for r in resize] == [[73]]  # round(64 * 256 / 224)
    with pytest.raises(ValueError, match="at least 8"):
        small_transforms(4, train=False)


def test_the_normalisation_is_imagenets():
    """The statistics the ImageNet-pretrained backbones were trained with (torchvision's), not just whatever the
    module defines: every other test reads the constants from the module itself."""
    assert IMAGENET_MEAN == (0.485, 0.456, 0.406) and IMAGENET_STD == (0.229, 0.224, 0.225)
