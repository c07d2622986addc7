"""EpochSampler against torch's DistributedSampler (the padding and the rank split) and against its own earlier
padding where that one was right."""

import math

import pytest
import torch
from torch.utils.data.distributed import DistributedSampler

from rgsiam.sampler import EpochSampler, epoch_generator


def _like_distributed_sampler(n, seed, epoch, rank, world):
    """DistributedSampler's padding and split of ``range(n)`` (shuffle off), mapped through the epoch's
    permutation: the indices EpochSampler documents."""
    perm = torch.randperm(n, generator=epoch_generator(seed, epoch)).tolist()
    ds = DistributedSampler(range(n), num_replicas=world, rank=rank, shuffle=False, drop_last=False)
    return [perm[i] for i in ds]


@pytest.mark.parametrize("n,world", [(1, 4), (1, 8), (2, 5), (3, 8), (5, 2), (7, 3), (10, 4), (12, 4), (9, 1)])
def test_every_rank_gets_len_indices_like_distributed_sampler(n, world):
    ranks = [list(EpochSampler(n, seed=3, epoch=1, rank=r, world=world)) for r in range(world)]
    for r, got in enumerate(ranks):
        assert got == _like_distributed_sampler(n, 3, 1, r, world)
        assert len(got) == len(EpochSampler(n, seed=3, epoch=1, rank=r, world=world)) == math.ceil(n / world)
    assert set(sum(ranks, [])) == set(range(n))  # every index is visited


def test_n_below_half_the_world_pads_every_rank():
    # n = 1, world = 4 used to give the ranks [1, 1, 0, 0] indices while __len__ said 1 (a DDP run would hang)
    assert [list(EpochSampler(1, 0, 0, r, 4)) for r in range(4)] == [[0]] * 4


def _old_indices(n, seed, epoch, rank, world, skip):
    """The padding before the fix, right whenever the padding is at most n (world = 1, or n >= world)."""
    idx = torch.randperm(n, generator=epoch_generator(seed, epoch)).tolist()
    idx += idx[: math.ceil(n / world) * world - n]
    return idx[rank::world][skip:]


@pytest.mark.parametrize("n,world", [(1, 1), (17, 1), (4, 4), (5, 4), (11, 2), (100, 8), (9, 7)])
def test_unchanged_for_world_1_and_n_at_least_world(n, world):
    for r in range(world):
        for skip in (0, 1):
            assert list(EpochSampler(n, 5, 2, r, world, skip)) == _old_indices(n, 5, 2, r, world, skip)


def test_empty_dataset():
    assert list(EpochSampler(0, 0, 0, 1, 4)) == [] and len(EpochSampler(0, 0, 0, 1, 4)) == 0


def test_epoch_streams_of_neighbouring_seeds_and_epochs_do_not_coincide():
    from rgsiam.sampler import EpochSampler, epoch_generator
    a = torch.randperm(50, generator=epoch_generator(0, 1))
    b = torch.randperm(50, generator=epoch_generator(1, 0))
    assert not torch.equal(a, b)
    assert list(EpochSampler(50, seed=1, epoch=0)) != list(EpochSampler(50, seed=0, epoch=1))


def test_len_counts_only_the_indices_left_after_skip():
    from rgsiam.sampler import EpochSampler
    for n, world, rank, skip, want in ((10, 1, 0, 4, 6), (10, 2, 1, 2, 3), (11, 2, 0, 6, 0), (3, 1, 0, 5, 0)):
        s = EpochSampler(n, seed=1, epoch=2, rank=rank, world=world, skip=skip)
        assert len(s) == len(list(s)) == want
