"""How many synthetic labels lie near ``w = 0``, where the literal ``L_Gq`` jumps (camera paths only).

    python benchmarks/hemisphere_cut.py    # the table of benchmarks/hemisphere_cut.md, in seconds, no rendering

rgsiam's ground-truth quaternions are put on ``w >= 0`` (docs/design.md). GlobalLoss's orientation term
``L_Gq = ||q - q_pred / ||q_pred|| ||`` (eq. ``global_ort_loss``) stays literal, so a sequence whose rotation
passes through ``w = 0`` gives two nearly equal views labels about 2 apart, and the network is asked to learn the
jump. This counts, for the scenes the presets and the demo train on, the frames within about 11.5 degrees of
that cut (``|w| < 0.1``) and the Next pairs (a frame and the next kept frame of its sequence) whose labels are
more than 1 apart although their sign-invariant distance is small. It reads the camera paths the renderer would
use, so it needs no rendering and chooses nothing.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

NEAR_CUT = 0.1  # |w| below it: within 2 asin(0.1) = 11.5 degrees of a rotation by 180 degrees


def scenes() -> dict:
    """``{label: SyntheticScene}``: the tiny and cpu presets' scenes and the demo's."""
    from rgsiam.data import SyntheticScene
    from rgsiam.demo import DEMO_LEVERS

    out = {f"{kind} {size}": SyntheticScene(kind, size)
           for size in ("tiny", "cpu") for kind in ("indoor", "outdoor")}
    out["indoor cpu, the demo's 16 sequences"] = SyntheticScene("indoor", "cpu", **DEMO_LEVERS["scene_params"])
    return out


def labels(scene) -> list:
    """Per sequence, the ``(m, 4)`` camera-to-world label quaternions (``w >= 0``) of its kept frames, as the
    loaders return them."""
    import torch

    from rgsiam.data import scenes as S
    from rgsiam.geometry import matrix_to_quat, qhemisphere

    out = []
    for s, (_, ypr) in enumerate(scene.trajectories(), start=1):
        keep = scene.kept_frames(s, len(ypr))
        out.append(qhemisphere(matrix_to_quat(torch.from_numpy(S.camera_matrix(ypr[keep])))))
    return out


def count(qs: list) -> dict:
    """Frames near the cut and Next pairs across it, over the sequences ``qs``."""
    import torch

    from rgsiam.geometry import quat_distance

    q = torch.cat(qs)
    near = int((q[:, 0].abs() < NEAR_CUT).sum())
    pairs = jumps = 0
    for seq in qs:
        a, b = seq[:-1], seq[1:]
        pairs += len(a)
        jumps += int((((a - b).norm(dim=1) > 1.0) & (quat_distance(a, b) < 0.5)).sum())
    return {"frames": len(q), "near": near, "pairs": pairs, "jumps": jumps}


def row(label: str, c: dict) -> str:
    return (f"| {label} | {c['frames']} | {c['near']} ({100 * c['near'] / c['frames']:.1f} %) | "
            f"{c['jumps']} of {c['pairs']} ({100 * c['jumps'] / c['pairs']:.2f} %) |")


def main(argv=None) -> int:
    import argparse

    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args(argv)
    print(f"| scene | frames | \\|w\\| < {NEAR_CUT} (within 11.5° of the cut) | Next pairs across the cut |")
    print("|:---|---:|---:|---:|")
    for label, scene in scenes().items():
        print(row(label, count(labels(scene))))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
