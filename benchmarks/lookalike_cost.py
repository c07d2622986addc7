"""What the look-alike evaluation costs on the cpu synthetic scenes, and how much the GIST size changes its mask.

    python benchmarks/lookalike_cost.py indoor|outdoor [--threads 1] [--sizes 128 64]

Loads the scene (rendered on first use), holds out the default validation sequence, describes the training part
and the test split by GIST at each size (untransformed images, rgsiam.gist.image_gist), marks the look-alike test
frames (rgsiam.evaluate.lookalike_frames with LOOKALIKE_THRESHOLDS) and prints the time per image, the look-alike
share, the retrieval medians and how often the masks of two sizes agree. The mask depends on the data only, so
an experiment computes it once per scene.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rgsiam.data import SyntheticScene, default_validation, holdout_sequences  # noqa: E402
from rgsiam.evaluate import LOOKALIKE_THRESHOLDS, lookalike_frames  # noqa: E402
from rgsiam.gist import image_gist  # noqa: E402


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("kind", choices=sorted(LOOKALIKE_THRESHOLDS))
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--sizes", type=int, nargs="+", default=[128, 64])
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    scene = SyntheticScene(a.kind, "cpu")
    train, test = scene.dataset("train", cache=True).preload(), scene.dataset("test", cache=True).preload()
    fit, val = holdout_sequences(train, default_validation(train))
    print(f"{a.kind}: training part {len(fit)} frames (sequences {sorted(set(fit.seq))}; validation "
          f"{sorted(set(val.seq))} held out), test {len(test)}; {a.threads} thread(s), load {os.getloadavg()[0]:.1f}")
    masks = {}
    for size in a.sizes:
        t = time.perf_counter()
        g_fit, g_test = image_gist(fit, size=size), image_gist(test, size=size)
        dt = time.perf_counter() - t
        fr = lookalike_frames(g_test, g_fit, test.x, test.q, fit.x, fit.q, *LOOKALIKE_THRESHOLDS[a.kind])
        masks[size] = fr["mask"]
        print(f"GIST size {size}: {len(fit) + len(test)} images in {dt:.1f} s "
              f"({1000 * dt / (len(fit) + len(test)):.1f} ms/image); look-alike share {fr['mask'].float().mean():.3f}; "
              f"nearest by GIST is a median {fr['pos'].median():.2f} m, {fr['rot'].median():.1f} deg away")
    for s1, s2 in zip(a.sizes, a.sizes[1:]):
        print(f"masks at sizes {s1} and {s2} agree on {(masks[s1] == masks[s2]).float().mean():.3f} of the frames")


if __name__ == "__main__":
    main()
