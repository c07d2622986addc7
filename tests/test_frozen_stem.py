"""Behaviour found untested by a mutation review of rgsiam/features (each test fails on a planted mistake there)."""

import pytest
import torch

from rgsiam.features import CropFeatureCache, FrozenStem
from rgsiam.model import SiameseNet


class Wide:
    """A pose dataset stand-in: 4 images 30 x 60 (wider than high)."""

    def __init__(self, n=4, h=30, w=60):
        g = torch.Generator().manual_seed(0)
        self.imgs = torch.rand(n, 3, h, w, generator=g)

    def __len__(self):
        return len(self.imgs)

    def image(self, i):
        return self.imgs[i]


def test_every_block_may_be_frozen():
    model = SiameseNet(backbone="compact", hidden=32)
    stem = FrozenStem(model.backbone, 4)  # all four blocks: 0 .. number of blocks
    assert len(stem.rest) == 0 and stem.stem(torch.randn(2, 3, 32, 32)).shape == (2, 256, 2, 2)
    with pytest.raises(ValueError, match="n_blocks"):
        FrozenStem(model.backbone, 5)


def test_stem_uses_running_statistics_even_after_a_plain_model_train():
    torch.manual_seed(0)
    model = SiameseNet(backbone="compact", hidden=32)
    stem = FrozenStem(model.backbone, 2)
    img = torch.randn(4, 3, 32, 32)
    want = stem.stem(img)
    stats = {k: v.clone() for k, v in stem.frozen.state_dict().items()}
    model.train()  # not stem.train(model): the frozen BatchNorm layers are now in training mode
    got = stem.stem(img)
    torch.testing.assert_close(got, want)
    assert all(torch.equal(v, stem.frozen.state_dict()[k]) for k, v in stats.items())  # running stats untouched


def test_crops_cover_every_position_of_a_wide_image():
    torch.manual_seed(0)
    model = SiameseNet(backbone="compact", hidden=32)
    stem = FrozenStem(model.backbone, 1)
    cache = CropFeatureCache(Wide(), stem, crops=60, size=16, resize=30, seed=0, dtype=torch.float32)
    H, W = 30, 60
    assert int(cache.top.min()) == 0 and int(cache.top.max()) == H - 16
    assert int(cache.left.min()) == 0 and int(cache.left.max()) == W - 16
