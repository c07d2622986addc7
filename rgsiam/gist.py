"""The GIST descriptor (Oliva and Torralba, 2001) in torch, and the paired-image similarity of tab:dataset_details.

The paper measures how alike the current and reference images of a pairing strategy are by the average
Euclidean distance between their GIST descriptors (tab:dataset_details, fig:Sim): "Next" pairs of 7-Scenes are at
0.05-0.10, "Random" pairs at 0.44-0.52. This module follows the LabelMe reference implementation (``LMgist.m``):

1. greyscale (mean of the channels), resize the shorter side to ``size`` and crop the centre square (bilinear,
   antialiased), scale the intensities to [0, 255];
2. ``prefilt`` with ``fc = 4``: ``log(1 + I)``, whitening (subtract a Gaussian low-pass of width
   ``fc / sqrt(log 2)`` cycles per image) and local contrast normalisation (divide by ``0.2 + local std``), with
   5 pixels of symmetric padding;
3. a bank of 32 Gabor filters (4 scales x 8 orientations, ``createGabor``'s parameterisation) applied in the
   frequency domain after 32 pixels of symmetric padding (no boundary artefacts);
4. the magnitude of each response averaged over a 4 x 4 grid of blocks: 32 x 16 = 512 numbers, ordered filter by
   filter (scale-major, then orientation), each block grid column-major as in MATLAB.

A constant image has an all-zero descriptor. Everything is batched: ``gist(images)`` with images
``(B, C, H, W)`` or ``(B, H, W)`` in [0, 1] returns ``(B, 512)``.
"""

from __future__ import annotations

import math
from functools import lru_cache

import torch
import torch.nn.functional as F
from torch import Tensor

from rgsiam.data.transforms import IMAGENET_MEAN, IMAGENET_STD

__all__ = ["gist", "gist_distance", "dataset_gist", "pair_distances", "pair_similarity", "gabor_bank",
           "prefilter", "image_gist", "nearest_neighbours"]

ORIENTATIONS = (8, 8, 8, 8)  # per scale, LMgist's default
BLOCKS = 4  # 4 x 4 grid
FC_PREFILT = 4.0
BOUNDARY = 32  # LMgist's boundaryExtension


def _symmetric_index(n: int, before: int, after: int) -> Tensor:
    """Indices of MATLAB's ``padarray(..., 'symmetric')`` (the edge pixel repeated) along an axis of length n."""
    i = torch.arange(-before, n + after)
    i = torch.where(i < 0, -i - 1, i)
    i = torch.where(i >= n, 2 * n - i - 1, i)
    if (i < 0).any() or (i >= n).any():
        raise ValueError(f"symmetric padding of {before}/{after} pixels needs an axis of at least that length, got {n}")
    return i


def _pad_symmetric(x: Tensor, before: int, after: int) -> Tensor:
    """Pad the last two axes of ``x`` (..., H, W) symmetrically by ``before`` / ``after`` pixels on each."""
    h, w = x.shape[-2:]
    x = x.index_select(-2, _symmetric_index(h, before, after).to(x.device))
    return x.index_select(-1, _symmetric_index(w, before, after).to(x.device))


@lru_cache(maxsize=8)
def gabor_bank(n: int, orientations: tuple[int, ...] = ORIENTATIONS) -> Tensor:
    """The Gabor transfer functions ``(sum(orientations), n, n)`` of ``createGabor`` in fft layout (DC at [0, 0]).

    Filter ``(scale i, orientation j)`` (from 0): ``exp(-10 a (fr / n / f0 - 1)^2 - 2 b pi t^2)`` with
    ``a = 0.35``, ``f0 = 0.3 / 1.85^i`` cycles per pixel, ``b = 16 o^2 / 32^2`` and ``t`` the frequency angle plus
    ``pi j / o`` wrapped to [-pi, pi].

    ``n`` must be even (``ValueError`` otherwise): ``createGabor``'s grid ``-n/2 : n/2-1`` holds the integer
    frequencies, with DC at ``fftshift``'s [0, 0], only for an even ``n``; for an odd one it is a grid of
    half-integers with no DC sample, not a Gabor bank, so there is no LMgist result to reproduce.
    """
    if n < 2 or n % 2:
        raise ValueError(f"n must be even and >= 2 (LMgist's createGabor grid -n/2:n/2-1), got {n}")
    fy, fx = torch.meshgrid(torch.arange(-n // 2, n - n // 2, dtype=torch.float64),
                            torch.arange(-n // 2, n - n // 2, dtype=torch.float64), indexing="ij")
    fr = torch.fft.ifftshift(torch.sqrt(fx**2 + fy**2))
    t = torch.fft.ifftshift(torch.atan2(fy, fx))
    filters = []
    for i, o in enumerate(orientations):
        for j in range(o):
            a, f0, b, th = 0.35, 0.3 / 1.85**i, 16.0 * o**2 / 32**2, math.pi / o * j
            tr = t + th
            tr = tr + 2 * math.pi * (tr < -math.pi) - 2 * math.pi * (tr > math.pi)
            filters.append(torch.exp(-10 * a * (fr / n / f0 - 1) ** 2 - 2 * b * math.pi * tr**2))
    return torch.stack(filters).float()


def _to_grey_square(images: Tensor, size: int, normalized) -> Tensor:
    """(B, C, H, W) or (B, H, W) -> (B, size, size) greyscale in [0, 255] (LMgist's first steps)."""
    if not isinstance(images, Tensor):
        raise ValueError(f"images must be a tensor, got {type(images).__name__}")
    if images.ndim == 3:
        images = images[:, None]
    if images.ndim != 4 or images.shape[1] not in (1, 3) or images.shape[0] == 0:
        raise ValueError(f"images must be (B, C, H, W) with C in (1, 3) or (B, H, W), B > 0; got {tuple(images.shape)}")
    x = images.float()
    if normalized == "auto":
        normalized = bool(x.min() < -1e-3 or x.max() > 1 + 1e-3)
    if normalized and x.shape[1] == 3:  # undo the ImageNet normalisation of the training transforms
        x = x * torch.tensor(IMAGENET_STD, device=x.device)[:, None, None] + torch.tensor(IMAGENET_MEAN, device=x.device)[:, None, None]
    x = x.mean(1, keepdim=True)
    h, w = x.shape[-2:]
    if (h, w) != (size, size):
        s = size / min(h, w)
        nh, nw = max(size, round(h * s)), max(size, round(w * s))
        x = F.interpolate(x, size=(nh, nw), mode="bilinear", align_corners=False, antialias=True)
        top, left = (nh - size) // 2, (nw - size) // 2
        x = x[..., top:top + size, left:left + size]
    x = x[:, 0]
    lo = x.amin(dim=(-2, -1), keepdim=True)
    x = x - lo
    hi = x.amax(dim=(-2, -1), keepdim=True)
    # a (numerically) constant image has no structure: all zeros, rather than rounding noise scaled to 255
    return torch.where(hi > 1e-5, 255.0 * x / hi.clamp_min(1e-5), torch.zeros_like(x))


@lru_cache(maxsize=8)
def _block_weights(n: int, blocks: int) -> Tensor:
    """``(blocks, n)`` averaging weights of LMgist's ``downN``: block k covers ``fix(linspace(0, n, blocks+1))``."""
    edges = [int(math.floor(v)) for v in torch.linspace(0, n, blocks + 1, dtype=torch.float64).tolist()]
    w = torch.zeros(blocks, n)
    for k in range(blocks):
        w[k, edges[k]:edges[k + 1]] = 1.0 / (edges[k + 1] - edges[k])
    return w


@lru_cache(maxsize=8)
def _lowpass_matrix(n: int, fc: float) -> Tensor:
    """``prefilt``'s Gaussian low-pass as a matrix: the filter is separable, ``gf(ky, kx) = g(ky) g(kx)``, so
    filtering an ``(n, n)`` image in the frequency domain equals ``C @ img @ C`` with the real symmetric
    circulant ``C = ifft(diag(g) fft(.))``: exactly the same result, by matrix products instead of FFTs."""
    s1 = fc / math.sqrt(math.log(2.0))
    f = torch.fft.fftfreq(n, d=1.0 / n, dtype=torch.float64)
    g = torch.exp(-(f**2) / s1**2)
    C = torch.fft.ifft(g[:, None] * torch.fft.fft(torch.eye(n, dtype=torch.float64), dim=0), dim=0).real
    return C.float()


def prefilter(img: Tensor, fc: float = FC_PREFILT) -> Tensor:
    """LMgist's ``prefilt``: whitening and local contrast normalisation of ``img`` (B, S, S) in [0, 255], S even.
    ``log(1 + I)``, 5 pixels of symmetric padding, ``out = x - lowpass(x)``,
    ``out / (0.2 + sqrt(|lowpass(out^2)|))``, cropped back to (B, S, S). An odd S is refused: ``prefilt`` then pads
    one more pixel by mirroring the padded image, which this does not reproduce, and :func:`gist` takes even
    sides only."""
    w = 5
    s = img.shape[-1]
    if s % 2 or img.shape[-2] != s:
        raise ValueError(f"prefilter needs square images of an even side, got {tuple(img.shape[-2:])}")
    x = _pad_symmetric(torch.log(img + 1.0), w, w)
    C = _lowpass_matrix(x.shape[-1], float(fc)).to(x.device)
    out = x - C @ x @ C
    localstd = torch.sqrt((C @ out.square() @ C).abs())
    out = out / (0.2 + localstd)
    return out[..., w:w + s, w:w + s]


def gist(images: Tensor, size: int = 128, orientations: tuple[int, ...] = ORIENTATIONS, blocks: int = BLOCKS,
         fc: float = FC_PREFILT, boundary: int = BOUNDARY, normalized="auto", chunk: int | None = None) -> Tensor:
    """GIST descriptors of a batch of images (LMgist's steps 1-4 of the module docstring), on the images' device.

    Args:
        images: ``(B, C, H, W)`` with C in (1, 3), or ``(B, H, W)``; values in [0, 1], or ImageNet-normalised.
        size: side of the square the images are resized and cropped to; even (see :func:`gabor_bank`).
        orientations: Gabor orientations per scale (LMgist: 8 at each of 4 scales).
        blocks: the descriptor averages each response over a ``blocks`` x ``blocks`` grid.
        fc: cut-off of ``prefilt``'s whitening, cycles per image.
        boundary: symmetric padding before filtering, pixels.
        normalized: True, False, or "auto" (undo the ImageNet normalisation when values leave [0, 1]).
        chunk: images per filtering pass; default: about 2M response values at a time on a CPU (one 128 x 128
            image), 64 images on a GPU. Memory is about ``chunk * 32 * (size + 2 boundary)^2 * 8`` bytes.

    Returns:
        ``(B, sum(orientations) * blocks^2)`` descriptors, ``(B, 512)`` by default. Exact to float32 rounding:
        spectrum lines where a filter is below 1e-6 of its peak are skipped.
    """
    if size < 16 or size % 2:
        raise ValueError(f"size must be even and >= 16 (LMgist's Gabor grid needs an even side), got {size}")
    if not 0 <= boundary <= size:
        raise ValueError(f"boundary must be in [0, size], got {boundary}")
    x = _to_grey_square(images, size, normalized)
    n = size + 2 * boundary
    orientations = tuple(int(o) for o in orientations)
    if chunk is None:  # CPU: about 2M response values at a time (one 128 x 128 image; more small ones)
        chunk = max(1, 2_000_000 // (sum(orientations) * n * n)) if x.device.type == "cpu" else 64
    if chunk < 1:
        raise ValueError(f"chunk must be >= 1, got {chunk}")
    plan = [(ids, transposed, R.to(x.device), Gs.to(x.device))
            for ids, transposed, R, Gs in _plan(n, orientations, _PRUNE_TOL)]
    P = _block_weights(size, blocks).to(x.device)  # (blocks, size)
    buffers: dict = {}
    nf = sum(orientations)
    out = [_gist_chunk(part, plan, P, nf, fc, boundary, buffers) for part in x.split(chunk)]
    return torch.cat(out)


def _gist_chunk(part: Tensor, plan: list, P: Tensor, nf: int, fc: float, boundary: int, buffers: dict) -> Tensor:
    """GIST of one chunk ``(b, size, size)`` of grey squares: whiten, pad, then per group of Gabor filters filter
    the kept spectrum lines in two 1-D inverse FFT passes and average ``|response|`` over the block grid ``P``
    ``(blocks, size)``. ``nf`` filters in all; ``buffers`` keeps the zero-filled second-pass buffers between
    chunks. Returns ``(b, nf * blocks^2)``, per filter the blocks column-major (row block fastest), as MATLAB's."""
    b, size, blocks = part.shape[0], part.shape[-1], P.shape[0]
    n, inner = size + 2 * boundary, slice(boundary, boundary + size)
    spec = torch.fft.fft2(_pad_symmetric(prefilter(part, fc), boundary, boundary))  # (b, ky, kx) complex
    spec_t = None
    v = torch.empty(b, nf, blocks, blocks, device=part.device)
    for gi, (ids, transposed, R, Gs) in enumerate(plan):
        if transposed and spec_t is None:
            spec_t = spec.transpose(-1, -2).contiguous()  # (b, kx, ky)
        S = spec_t if transposed else spec
        nk, k = R.shape
        # the filter's non-zero lines of the spectrum only, times the filter: (b, F, k, n)
        Y = S.index_select(1, R.reshape(-1)).view(b, nk, k, n)
        Y = torch.view_as_complex(torch.view_as_real(Y) * Gs)
        Z = torch.fft.ifft(Y, dim=-1)[..., inner]  # first pass, cropped: (b, F, k, size)
        # second pass along the pruned axis: the kept lines in a zero buffer (reused: the same places are
        # overwritten every time, the others stay zero)
        if (gi, b) not in buffers:
            buffers[(gi, b)] = Z.new_zeros(b, nk, size, n)
        full = buffers[(gi, b)]
        full.scatter_(-1, R[None, :, None, :].expand(b, nk, size, k), Z.transpose(-1, -2))
        r = torch.view_as_real(torch.fft.ifft(full, dim=-1)[..., inner])
        mag = torch.addcmul(r[..., 0] * r[..., 0], r[..., 1], r[..., 1]).sqrt_()  # |response|
        blk = P @ mag @ P.T  # (b, F, block of the first axis, block of the second)
        # transposed: axes (y, x), i.e. (row, column); otherwise (x, y)
        v[:, ids] = blk if not transposed else blk.transpose(-1, -2)
    return v.reshape(b, -1)


_PRUNE_TOL = 1e-6  # spectrum lines where a filter stays below this fraction of its peak are skipped


@lru_cache(maxsize=8)
def _plan(n: int, orientations: tuple[int, ...], tol: float):
    """Groups of filters sharing a pruning pattern. A Gabor filter is (numerically) zero on most rows or columns
    of the spectrum (a half-plane, and a band for the coarse scales), so its inverse FFT is done in two 1-D
    passes: first along the lines it does not vanish on (``k`` of ``n``), then along the other axis.

    Returns ``[(filter ids, transposed, R (F, k) kept lines, G on those lines (F, k, n, 2))]``; ``transposed``
    means columns are pruned (the spectrum is processed as ``(kx, ky)``).
    """
    G = gabor_bank(n, orientations)
    groups: dict = {}
    start = 0
    for scale, o in enumerate(orientations):
        for f in range(start, start + o):
            g = G[f] / G[f].max()
            rows, cols = g.amax(1), g.amax(0)  # per ky line, per kx line
            by_cols = int((cols > tol).sum()) < int((rows > tol).sum())
            groups.setdefault((scale, by_cols), []).append((f, cols if by_cols else rows))
        start += o
    plan = []
    for (_, by_cols), items in groups.items():
        k = max(int((m > tol).sum()) for _, m in items)
        R = torch.stack([torch.topk(m, k).indices.sort().values for _, m in items])  # (F, k)
        Gs = torch.stack([(G[f].T if by_cols else G[f])[r] for (f, _), r in zip(items, R)])  # (F, k, n)
        plan.append(([f for f, _ in items], by_cols, R, Gs[..., None].expand(*Gs.shape, 2).contiguous()))
    return plan


def gist_distance(a: Tensor, b: Tensor, **kwargs) -> Tensor:
    """Euclidean distance ``(B,)`` between the GIST descriptors of images ``a`` and ``b`` (both (B, C, H, W)),
    or between descriptors when both are already ``(B, 512)`` (``(512,)`` gives a scalar)."""
    if a.shape != b.shape:
        raise ValueError(f"a and b must have the same shape, got {tuple(a.shape)} and {tuple(b.shape)}")
    if a.ndim >= 3:
        a, b = gist(a, **kwargs), gist(b, **kwargs)
    return torch.linalg.vector_norm(a.float() - b.float(), dim=-1)


def dataset_gist(dataset, batch_size: int = 32, progress: bool = False, key: str = "image", **kwargs) -> Tensor:
    """GIST descriptors ``(N, 512)`` of every ``item[key]`` of a dataset, in order."""
    if len(dataset) == 0:
        raise ValueError("dataset_gist: the dataset is empty")
    from torch.utils.data import DataLoader

    loader = DataLoader(range(len(dataset)), batch_size=batch_size)
    if progress:
        from tqdm.auto import tqdm

        loader = tqdm(loader, desc="gist", leave=False)
    return torch.cat([gist(torch.stack([torch.as_tensor(dataset[int(i)][key]) for i in idx]), **kwargs)
                      for idx in loader])


def pair_distances(dataset, strategy: str | None = None, seed: int = 0, batch_size: int = 32,
                   progress: bool = False, **kwargs) -> Tensor:
    """GIST distance ``(N,)`` between each current image and its reference.

    ``dataset`` is a PairDataset (its ``.base`` and ``.ref_index`` are used, so every frame is described once),
    or a base dataset (SevenScenes, Cambridge) together with ``strategy`` ("next" | "random", with ``seed``),
    from which a PairDataset is built. Items of a pair dataset without ``.base`` are read as ``image`` /
    ``image_ref``."""
    if hasattr(dataset, "ref_index"):
        if strategy is not None and getattr(dataset, "strategy", strategy) != strategy:
            raise ValueError(f"the PairDataset uses strategy {dataset.strategy!r}, not {strategy!r}")
        pairs = dataset
    elif strategy is None:
        raise ValueError("pass a PairDataset, or a base dataset and strategy='next' | 'random'")
    else:
        from rgsiam.data import PairDataset

        pairs = PairDataset(dataset, strategy=strategy, seed=seed)
    ref = torch.as_tensor(pairs.ref_index).long()
    base = getattr(pairs, "base", None)
    if base is not None and len(base) == len(ref):
        g = dataset_gist(base, batch_size=batch_size, progress=progress, **kwargs)
        return torch.linalg.vector_norm(g - g[ref], dim=-1)
    g = dataset_gist(pairs, batch_size=batch_size, progress=progress, **kwargs)
    g_ref = dataset_gist(pairs, batch_size=batch_size, key="image_ref", **kwargs)
    return torch.linalg.vector_norm(g - g_ref, dim=-1)


def pair_similarity(dataset, strategy: str | None = None, seed: int = 0, batch_size: int = 32,
                    progress: bool = False, **kwargs) -> float:
    """Average Euclidean GIST distance of paired images (tab:dataset_details): lower means more similar pairs.
    Arguments as :func:`pair_distances`."""
    return float(pair_distances(dataset, strategy, seed=seed, batch_size=batch_size, progress=progress,
                                **kwargs).mean())


# ----------------------------------------------------------------------------------------------------------
# Retrieval: the nearest training image of each test image (for rgsiam.evaluate.lookalike_frames)
# ----------------------------------------------------------------------------------------------------------


def image_gist(dataset, batch_size: int = 64, progress: bool = False, **kwargs) -> Tensor:
    """GIST descriptors ``(N, 512)`` of a pose dataset's *untransformed* images ``dataset.image(i)``
    ``(3, H, W)`` in [0, 1], in order: no random crop, so a descriptor depends on the image alone (the right input
    for retrieval). ``kwargs`` go to :func:`gist` (e.g. ``size=64`` for a quarter of the cost)."""
    if len(dataset) == 0:
        raise ValueError("image_gist: the dataset is empty")
    if not hasattr(dataset, "image"):
        raise ValueError(f"image_gist needs a dataset with .image(i) (SevenScenes, Cambridge, a SequenceSubset), "
                         f"got {type(dataset).__name__}")
    ids = range(len(dataset))
    if progress:
        from tqdm.auto import tqdm

        ids = tqdm(ids, desc="gist", leave=False)
    out, batch = [], []
    for i in ids:
        batch.append(dataset.image(i))
        if len(batch) == batch_size or i == len(dataset) - 1:
            out.append(gist(torch.stack(batch), **kwargs))
            batch = []
    return torch.cat(out)


def nearest_neighbours(query: Tensor, database: Tensor, chunk: int = 1024) -> tuple[Tensor, Tensor]:
    """Index ``(M,)`` and Euclidean distance ``(M,)`` of the nearest row of ``database`` ``(N, D)`` for each row of
    ``query`` ``(M, D)`` (descriptors such as GIST, or backbone features). Ties go to the lowest index. Computed in
    float64, ``chunk`` query rows at a time (memory ``chunk * N * 8`` bytes)."""
    for t, n in ((query, "query"), (database, "database")):
        if not isinstance(t, Tensor) or t.ndim != 2 or t.shape[0] == 0:
            shape = tuple(t.shape) if isinstance(t, Tensor) else type(t).__name__
            raise ValueError(f"{n} must be a non-empty (rows, D) tensor, got {shape}")
    if query.shape[1] != database.shape[1]:
        raise ValueError(f"query and database descriptors differ in length: {query.shape[1]} vs {database.shape[1]}")
    db = database.detach().double()
    idx, dist = [], []
    for part in query.detach().double().split(max(1, int(chunk))):
        d = torch.cdist(part, db, compute_mode="donot_use_mm_for_euclid_dist")
        v, i = d.min(dim=1)
        idx.append(i)
        dist.append(v)
    return torch.cat(idx), torch.cat(dist).float()
