"""How far the validation and test frames of the demo's scene lie from the training frames (poses only).

    python benchmarks/split_distances.py     # renders the 6-, 8-, 12- and 16-sequence scenes if they are not there

For every validation / test frame: the distance to the nearest training camera position, and to the nearest
one whose orientation is within 30°. A regressor that interpolates between training poses does well where
these distances are small; a split whose frames lie farther away asks it to extrapolate. Reads camera poses
only, no model and no prediction, so it chooses nothing; ``benchmarks/demo_levers.md`` uses it, after the fact,
to explain why validation and test disagree.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for _p in (ROOT, ROOT / "benchmarks"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))


def nearest_training_distances(train, other, max_deg: float = 30.0):
    """``(d_any, d_oriented)``, each ``(N,)``: the distance (m) from each frame of ``other`` to the nearest
    training position, and to the nearest among training frames within ``max_deg`` of its orientation."""
    import torch

    from rgsiam.geometry import rotation_error_deg

    d = torch.cdist(other.x.double(), train.x.double())  # (N, M)
    ang = rotation_error_deg(other.q.double()[:, None, :], train.q.double()[None, :, :])  # (N, M), degrees
    far = torch.full_like(d, float("inf"))
    return d.min(1).values, torch.where(ang < max_deg, d, far).min(1).values


# The scenes the demo-levers study trained on: the demo's 6 sequences, 8 (rounds 4-8), 12 (rounds 4, 7-9) and
# 16 (round 9). Sequences 1-6 are the same frames in all of them; the validation sequence is 5 and the test
# split 3 and 6.
def _more(n: int) -> dict:
    return {"scene_params": {"width": 96, "height": 72, "sequences": n}, "val_sequences": [5]}


SCENES = {"6 sequences (the demo as it stood)": {}, "8 sequences (rounds 4-8)": _more(8),
          "12 sequences (rounds 4, 7-9)": _more(12), "16 sequences (round 9)": _more(16)}


def main(argv=None) -> int:
    import argparse

    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args(argv)  # --help, before any rendering
    import torch
    from demo_levers import lever_config

    from rgsiam.build import build_splits

    print("| scene | split | frames | training frames | nearest training position: median | within 30°: median | "
          "within 30°: 75 % |")
    print("|:---|:---|---:|---:|---:|---:|---:|")
    for label, over in SCENES.items():
        splits = build_splits(lever_config(over, 0))
        for name, ds in (("val", splits.val), ("test", splits.test)):
            d_any, d_or = nearest_training_distances(splits.train, ds)
            print(f"| {label} | {name} | {len(ds)} | {len(splits.train)} | {d_any.median():.3f} m | "
                  f"{d_or.median():.3f} m | {torch.quantile(d_or, 0.75):.3f} m |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
