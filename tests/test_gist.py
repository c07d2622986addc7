"""Tests of rgsiam.gist: the GIST descriptor's invariants, an independent numpy re-derivation of LMgist, and
paired-image similarity (tab:dataset_details)."""

import numpy as np
import pytest
import torch
from torch.utils.data import Dataset

from rgsiam import gist as G
from rgsiam.data.transforms import IMAGENET_MEAN, IMAGENET_STD


def camera_crops():
    """Two crops of one photograph 3 pixels apart, and a crop of another photograph: (3, 1, 96, 96) in [0, 1]."""
    import skimage.data as skd  # a declared test dependency (requirements.txt)
    cam = torch.tensor(skd.camera(), dtype=torch.float32) / 255
    other = torch.tensor(skd.astronaut(), dtype=torch.float32).mean(-1) / 255
    a, b, c = cam[100:292, 150:342], cam[103:295, 150:342], other[50:242, 150:342]
    return torch.stack([a, b, c])[:, None, ::2, ::2].contiguous()


def test_shape_finite_and_deterministic():
    x = torch.rand(3, 3, 40, 56, generator=torch.Generator().manual_seed(0))
    g = G.gist(x, size=48, boundary=16)
    assert g.shape == (3, 512) and g.dtype == torch.float32 and torch.isfinite(g).all()
    assert (g >= 0).all() and g.abs().sum() > 0
    assert torch.equal(g, G.gist(x, size=48, boundary=16))
    assert G.gist(x[:, 0], size=32, orientations=(4, 4), blocks=2).shape == (3, 32)


def test_constant_image_gives_zero_descriptor_and_scale_is_defined():
    g = G.gist(torch.full((2, 3, 48, 48), 0.7), size=32, boundary=16)
    assert torch.allclose(g, torch.zeros_like(g), atol=1e-6)
    x = torch.rand(1, 1, 32, 32, generator=torch.Generator().manual_seed(1))
    # intensities are rescaled to [0, 255] first: brightness and contrast changes do not matter
    assert torch.allclose(G.gist(x, size=32, boundary=16), G.gist(0.2 + 0.5 * x, size=32, boundary=16), atol=1e-5)


def test_shifted_image_is_closer_than_an_unrelated_one():
    a, b, c = G.gist(camera_crops(), size=64, boundary=16)
    assert float((a - b).norm()) < 0.5 * float((a - c).norm())
    d = G.gist_distance(a[None], c[None])
    assert d.shape == (1,) and float(d) == pytest.approx(float((a - c).norm()))


def test_batching_equals_one_by_one_and_input_forms():
    x = torch.rand(3, 3, 36, 36, generator=torch.Generator().manual_seed(2))
    batched = G.gist(x, size=32, boundary=16, chunk=3)
    single = torch.cat([G.gist(x[i:i + 1], size=32, boundary=16) for i in range(3)])
    assert torch.allclose(batched, single, atol=1e-5)
    grey = x.mean(1)
    assert torch.allclose(G.gist(grey, size=32, boundary=16), batched, atol=1e-4)
    mean, std = torch.tensor(IMAGENET_MEAN)[:, None, None], torch.tensor(IMAGENET_STD)[:, None, None]
    assert torch.allclose(G.gist((x - mean) / std, size=32, boundary=16), batched, atol=1e-4)


def _lmgist_numpy(img, size, orientations, blocks, boundary, fc=4.0):
    """LMgist.m step by step in numpy (meshgrid + fftshift, np.pad 'symmetric', loops), for one (size, size)
    greyscale image already in [0, 255]."""
    w = 5
    s1 = fc / np.sqrt(np.log(2))
    x = np.pad(np.log(img + 1.0), w, mode="symmetric")
    n = x.shape[0] + x.shape[0] % 2
    x = np.pad(x, ((0, n - x.shape[0]), (0, n - x.shape[1])), mode="symmetric")
    fx, fy = np.meshgrid(np.arange(-n / 2, n / 2), np.arange(-n / 2, n / 2))
    gf = np.fft.fftshift(np.exp(-(fx**2 + fy**2) / s1**2))
    out = x - np.real(np.fft.ifft2(np.fft.fft2(x) * gf))
    out = out / (0.2 + np.sqrt(np.abs(np.fft.ifft2(np.fft.fft2(out**2) * gf))))
    out = out[w:w + size, w:w + size]
    p = np.pad(out, boundary, mode="symmetric")
    m = p.shape[0]
    fx, fy = np.meshgrid(np.arange(-m / 2, m / 2), np.arange(-m / 2, m / 2))
    fr, t = np.fft.fftshift(np.sqrt(fx**2 + fy**2)), np.fft.fftshift(np.angle(fx + 1j * fy))
    F = np.fft.fft2(p)
    edges = np.floor(np.linspace(0, size, blocks + 1)).astype(int)
    feats = []
    for i, o in enumerate(orientations):
        for j in range(o):
            tr = t + np.pi / o * j
            tr = tr + 2 * np.pi * (tr < -np.pi) - 2 * np.pi * (tr > np.pi)
            g = np.exp(-10 * 0.35 * (fr / m / (0.3 / 1.85**i) - 1) ** 2 - 2 * (16 * o**2 / 32**2) * np.pi * tr**2)
            ig = np.abs(np.fft.ifft2(F * g))[boundary:boundary + size, boundary:boundary + size]
            v = np.array([[ig[edges[a]:edges[a + 1], edges[b]:edges[b + 1]].mean() for b in range(blocks)]
                          for a in range(blocks)])
            feats.append(v.reshape(-1, order="F"))
    return np.concatenate(feats)


def test_matches_a_numpy_rederivation_of_lmgist():
    x = camera_crops()[2:, :, :64, :64]  # (1, 1, 64, 64): no resize
    ours = G.gist(x, size=64, boundary=16)[0].double().numpy()
    img = x[0, 0].double().numpy()
    img = 255 * (img - img.min()) / (img.max() - img.min())
    ref = _lmgist_numpy(img, 64, (8, 8, 8, 8), 4, 16)
    assert np.abs(ours - ref).max() < 1e-4 * np.abs(ref).max()


def test_gabor_bank_layout():
    bank = G.gabor_bank(64)
    assert bank.shape == (32, 64, 64) and float(bank.max()) <= 1.0
    ky, kx = divmod(int(bank[0].argmax()), 64)
    assert (ky, kx) == (0, round(0.3 * 64))  # scale 0, orientation 0: peak at fx = 0.3 cycles/pixel, fy = 0
    ky, kx = divmod(int(bank[8 * 3].argmax()), 64)
    assert (ky, kx) == (0, round(0.3 / 1.85**3 * 64))


def test_bad_inputs():
    with pytest.raises(ValueError):
        G.gist(torch.rand(3, 32, 32, 2))
    with pytest.raises(ValueError):
        G.gist(torch.rand(0, 3, 32, 32))
    with pytest.raises(ValueError):
        G.gist(np.zeros((1, 32, 32)))
    with pytest.raises(ValueError):
        G.gist(torch.rand(1, 32, 32), size=8)
    with pytest.raises(ValueError):
        G.gist_distance(torch.rand(2, 512), torch.rand(3, 512))


class Frames(Dataset):
    """A base dataset: a slow pan over one photograph (consecutive frames are alike)."""

    def __init__(self, n=6):
        self.src = camera_crops()[0, 0]  # (96, 96)
        self.n = n

    def __len__(self):
        return self.n

    def __getitem__(self, i):
        img = torch.roll(self.src, shifts=4 * i, dims=1)[None, 16:80, 16:80].expand(3, 64, 64)
        return dict(image=img, x=torch.zeros(3), q=torch.tensor([1.0, 0, 0, 0]), index=i)


class Pairs(Dataset):
    """PairDataset-like: .base, .ref_index, .strategy and items with image / image_ref."""

    def __init__(self, base, ref_index, strategy):
        self.base, self.frames, self.ref_index, self.strategy = base, base, torch.as_tensor(ref_index), strategy

    def __len__(self):
        return len(self.ref_index)

    def __getitem__(self, i):
        return dict(image=self.frames[i]["image"], image_ref=self.frames[int(self.ref_index[i])]["image"])


def test_pair_similarity_next_pairs_are_more_alike_than_far_pairs():
    base = Frames(6)
    nxt = Pairs(base, [1, 2, 3, 4, 5, 4], "next")
    far = Pairs(base, [3, 4, 5, 0, 1, 2], "random")
    kw = dict(size=32, boundary=16)
    s_next, s_far = G.pair_similarity(nxt, **kw), G.pair_similarity(far, **kw)
    assert 0 < s_next < s_far
    d = G.pair_distances(nxt, **kw)
    assert d.shape == (6,) and float(d[5]) == pytest.approx(float(d[4]), abs=1e-5)  # pairs (5, 4) and (4, 5)
    nobase = Pairs(base, [1, 2, 3, 4, 5, 4], "next")
    nobase.base = None  # falls back to reading image / image_ref from the items
    assert G.pair_similarity(nobase, **kw) == pytest.approx(s_next, rel=1e-4)
    with pytest.raises(ValueError):
        G.pair_similarity(base)  # a base dataset needs a strategy
    with pytest.raises(ValueError):
        G.pair_similarity(nxt, strategy="random")


def test_next_pairs_are_more_similar_than_random_on_a_synthetic_scene():
    """The direction of tab:dataset_details (Next < Random) on the tiny synthetic indoor scene."""
    from rgsiam import data
    base = data.SyntheticScene("indoor", "tiny").dataset("test")
    kw = dict(size=32, boundary=16)
    s_next = G.pair_similarity(base, "next", **kw)
    s_random = G.pair_similarity(data.PairDataset(base, "random", seed=0), **kw)
    assert 0 < s_next < s_random


def test_odd_sizes_are_rejected_like_lmgist_defines_them():
    # createGabor's grid -n/2:n/2-1 is integer-valued with DC at fftshift's [0, 0] only for an even n, so an odd
    # size has no LMgist definition
    for n in (9, 33, 65):
        with pytest.raises(ValueError, match="even"):
            G.gabor_bank(n)
    with pytest.raises(ValueError, match="even"):
        G.gist(torch.rand(1, 3, 40, 40), size=33, boundary=8)
    for shape in ((1, 33, 33), (1, 32, 34)):  # prefilt pads an odd side once more, mirroring the padded image
        with pytest.raises(ValueError, match="square images of an even side"):
            G.prefilter(torch.rand(*shape) * 255)


def test_even_gabor_bank_has_dc_at_the_origin_and_the_fft_symmetry():
    n = 48
    bank = G.gabor_bank(n).double()
    assert bank.shape == (32, n, n)
    k = torch.fft.fftfreq(n, d=1.0 / n, dtype=torch.float64)  # integer frequencies in fft layout, DC first
    fy, fx = torch.meshgrid(k, k, indexing="ij")
    fr = torch.sqrt(fx**2 + fy**2)
    want = torch.exp(-10 * 0.35 * (fr / n / 0.3 - 1) ** 2 - 2 * (16 * 64 / 32**2) * np.pi * torch.atan2(fy, fx) ** 2)
    assert torch.allclose(bank[0], want, atol=1e-6)  # scale 0, orientation 0, from fftfreq's own layout
    flip = torch.roll(bank[0].flip(0), 1, 0)  # ky -> -ky (mod n): orientation 0 is symmetric about fy = 0
    assert torch.allclose(bank[0], flip, atol=1e-7)


def test_a_wide_image_is_centre_cropped_not_squashed_or_corner_cropped():
    x = torch.rand(1, 1, 32, 48, generator=torch.Generator().manual_seed(0))
    want = G.gist(x[..., 8:40].contiguous(), size=32, boundary=16)  # shorter side already 32: the centre square
    got = G.gist(x, size=32, boundary=16)
    assert torch.allclose(got, want, atol=1e-5)
    assert not torch.allclose(got, G.gist(x[..., :32].contiguous(), size=32, boundary=16), atol=1e-3)


def test_a_dark_imagenet_normalised_image_is_recognised():
    x = 0.3 * torch.rand(1, 3, 32, 32, generator=torch.Generator().manual_seed(1))  # values in [0, 0.3]
    mean, std = torch.tensor(IMAGENET_MEAN)[:, None, None], torch.tensor(IMAGENET_STD)[:, None, None]
    xn = (x - mean) / std
    assert float(xn.max()) < 1  # all values below 1: only the min shows it is normalised
    assert torch.allclose(G.gist(xn, size=32, boundary=16), G.gist(x, size=32, boundary=16), atol=1e-4)


def test_the_resize_is_antialiased():
    import torch.nn.functional as F

    x = torch.rand(1, 1, 64, 64, generator=torch.Generator().manual_seed(2))
    aa = F.interpolate(x, size=(32, 32), mode="bilinear", align_corners=False, antialias=True)
    plain = F.interpolate(x, size=(32, 32), mode="bilinear", align_corners=False, antialias=False)
    got = G.gist(x, size=32, boundary=16)
    assert torch.allclose(got, G.gist(aa, size=32, boundary=16), atol=1e-5)
    assert not torch.allclose(got, G.gist(plain, size=32, boundary=16), atol=1e-3)


def test_matches_the_numpy_rederivation_at_other_orientations_blocks_and_cut_off():
    # 6 and 4 orientations set the Gabor widths and angles per scale; 3 blocks of 64 pixels are uneven (LMgist's
    # fix(linspace): 21, 21, 22); fc reaches prefilt's whitening
    x = camera_crops()[2:, :, :64, :64]
    ours = G.gist(x, size=64, orientations=(6, 4), blocks=3, fc=2.0, boundary=16)[0].double().numpy()
    img = x[0, 0].double().numpy()
    ref = _lmgist_numpy(255 * (img - img.min()) / (img.max() - img.min()), 64, (6, 4), 3, 16, fc=2.0)
    assert ours.shape == (90,) and np.abs(ours - ref).max() < 1e-4 * np.abs(ref).max()


def test_the_longer_side_is_rounded_and_an_odd_margin_floored_as_in_imresizecrop():
    import torch.nn.functional as F

    # 20 x 31 to 16: the longer side becomes round(31 * 0.8) = 25 (not 24), the crop starts at floor(9 / 2) = 4
    x = torch.rand(1, 1, 20, 31, generator=torch.Generator().manual_seed(3))

    def resized(w):
        return F.interpolate(x, size=(16, w), mode="bilinear", align_corners=False, antialias=True)

    got = G.gist(x, size=16, boundary=8)
    assert torch.allclose(got, G.gist(resized(25)[..., 4:20].contiguous(), size=16, boundary=8), atol=1e-5)
    for wrong in (resized(24)[..., 4:20], resized(25)[..., 5:21]):
        assert not torch.allclose(got, G.gist(wrong.contiguous(), size=16, boundary=8), atol=1e-3)


def test_settings_out_of_range_and_empty_datasets_are_refused_naming_them():
    x = torch.rand(1, 32, 32)
    with pytest.raises(ValueError, match="size must be even and >= 16"):
        G.gist(x, size=8, boundary=4)
    with pytest.raises(ValueError, match=r"boundary must be in \[0, size\], got 33"):
        G.gist(x, size=32, boundary=33)
    with pytest.raises(ValueError, match="chunk must be >= 1, got 0"):
        G.gist(x, size=32, boundary=16, chunk=0)
    with pytest.raises(ValueError, match="symmetric padding of 5/5 pixels needs an axis of at least that length"):
        G.prefilter(255 * torch.rand(1, 4, 4))
    empty = type("Empty", (), {"__len__": lambda self: 0, "image": lambda self, i: None})()
    for describe in (G.dataset_gist, G.image_gist):
        with pytest.raises(ValueError, match="the dataset is empty"):
            describe(empty)


def test_gist_distance_describes_colour_and_grey_images():
    g = torch.Generator().manual_seed(5)
    a, b = torch.rand(2, 3, 32, 32, generator=g), torch.rand(2, 3, 32, 32, generator=g)
    want = (G.gist(a, size=32, boundary=16) - G.gist(b, size=32, boundary=16)).norm(dim=1)
    assert torch.allclose(G.gist_distance(a, b, size=32, boundary=16), want, atol=1e-5)
    grey = G.gist_distance(a.mean(1), b.mean(1), size=32, boundary=16)  # (B, H, W) images, not descriptors
    assert grey.shape == (2,) and torch.allclose(grey, want, atol=1e-3)
