"""Behaviour found untested by a mutation review of rgsiam/scene_checks (each test fails on a planted mistake there)."""

import torch

from rgsiam.data import SyntheticScene
from rgsiam.geometry import position_error
from rgsiam.gist import dataset_gist
from rgsiam.scene_checks import _extent, aliased_pair


def test_aliased_pair_indexes_the_training_split_and_medians_far_pairs():
    rec = aliased_pair("indoor", "tiny", stride=3, min_distance=0.3)
    train = SyntheticScene("indoor", "tiny").dataset("train")
    i, j = rec["i"], rec["j"]
    assert i % 3 == 0 and j % 3 == 0  # members of the subsample, as indices into the training split
    assert abs(float(position_error(train.x[i].float(), train.x[j].float())) - rec["position_distance"]) < 1e-5
    assert rec["paths"] == [str(train.paths[i]).replace("\\", "/"), str(train.paths[j]).replace("\\", "/")]
    idx = list(range(0, len(train), 3))
    g = dataset_gist(torch.utils.data.Subset(train, idx)).double()
    x = train.x[idx].float()
    far = position_error(x[:, None], x[None]) >= 0.3
    assert abs(rec["all_median_gist"] - float(torch.cdist(g, g)[far].median())) < 1e-9



def test_extent_is_the_two_largest_sides():
    x = torch.tensor([[0.0, 0.0, 0.0], [3.0, 1.0, 0.5], [1.0, 5.0, 0.2]])
    assert _extent(x) == (5.0, 3.0)


def test_similarity_rows_use_the_seed_and_the_two_largest_sides():
    from rgsiam.gist import pair_similarity
    from rgsiam.scene_checks import similarity_rows

    train = SyntheticScene("indoor", "tiny").dataset("train")
    (row,) = similarity_rows(("indoor",), size="tiny", seed=3)
    assert row["random"] == pair_similarity(train, "random", seed=3) != pair_similarity(train, "random", seed=0)
    side = sorted((train.x.max(0).values - train.x.min(0).values).tolist(), reverse=True)
    assert row["extent"] == side[:2]
