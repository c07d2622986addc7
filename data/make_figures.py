"""Draw data/frames.png and data/trajectory.png from the cpu synthetic scenes (python data/make_figures.py).

Renders the scenes first when they are not on disk yet (a few minutes on two cores).
"""

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402
from PIL import Image  # noqa: E402

from rgsiam.data import SyntheticScene  # noqa: E402
from rgsiam.geometry import quat_to_matrix, rotation_error_deg  # noqa: E402

HERE = Path(__file__).resolve().parent


def _save(fig, path, dpi=80):
    """Save as a 256-colour PNG (small enough to commit)."""
    buf = io.BytesIO()
    fig.savefig(buf, dpi=dpi, format="png")
    plt.close(fig)
    Image.open(buf).convert("RGB").quantize(256, dither=Image.Dither.NONE).save(path, optimize=True)


def _lookalike(ds):
    """Indices (i, j) of two frames with near-identical thumbnails but poses > 1.5 m or > 90 deg apart."""
    imgs = torch.stack([ds.image(i) for i in range(0, len(ds), 5)])
    t = torch.nn.functional.adaptive_avg_pool2d(imgs, (12, 16)).flatten(1)
    t = t - t.mean(1, keepdim=True)
    t = t / t.norm(dim=1, keepdim=True)
    idx = torch.arange(0, len(ds), 5)
    x, q = ds.x[idx], ds.q[idx]
    n = len(idx)
    far = (torch.cdist(x, x) > 1.5) | (rotation_error_deg(q[:, None].expand(n, n, 4), q[None].expand(n, n, 4)) > 90)
    sim = torch.where(far, t @ t.T, torch.tensor(-2.0))
    k = int(sim.argmax())
    return int(idx[k // n]), int(idx[k % n])


def frames_figure(indoor, outdoor, path):
    fig, axes = plt.subplots(3, 4, figsize=(10, 6.2))
    for ax, i in zip(axes[0], range(0, 40, 10)):
        ax.imshow(indoor.image(i).permute(1, 2, 0))
        ax.set_title(f"indoor seq {indoor.seq[i]} frame {indoor.frame[i]}", fontsize=8)
    a, b = _lookalike(indoor)
    for ax, i in zip(axes[1][:2], (a, b)):
        ax.imshow(indoor.image(i).permute(1, 2, 0))
        x = indoor.x[i]
        ax.set_title(f"look-alike: x=({x[0]:.1f}, {x[1]:.1f}) m", fontsize=8)
    d = (indoor.x[a] - indoor.x[b]).norm()
    r = rotation_error_deg(indoor.q[a], indoor.q[b])
    axes[1][1].set_xlabel(f"{d:.1f} m, {r:.0f} deg apart", fontsize=8)
    for ax, i in zip(axes[1][2:], (200, 400)):
        ax.imshow(indoor.image(i).permute(1, 2, 0))
        ax.set_title(f"indoor seq {indoor.seq[i]} frame {indoor.frame[i]}", fontsize=8)
    for ax, i in zip(axes[2], (0, 60, 120, 180)):
        ax.imshow(outdoor.image(i).permute(1, 2, 0))
        ax.set_title(f"outdoor {outdoor.paths[i]}", fontsize=8)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    _save(fig, path)


def _topdown(ax, scene, sets, scale):
    scene.trajectories()
    boxes = scene._world[0]
    for n, lo, hi in zip(boxes.names, boxes.lo, boxes.hi):
        if n in ("ground", "park"):
            continue
        ax.add_patch(plt.Rectangle((lo[0], lo[1]), hi[0] - lo[0], hi[1] - lo[1], fill=n != "room", alpha=0.25 if n != "room" else 1,
                                   color="0.4", lw=1))
    for ds, style in sets:
        for s in sorted(set(ds.seq)):
            idx = torch.tensor([i for i in range(len(ds)) if ds.seq[i] == s])
            x = ds.x[idx]
            ax.plot(x[:, 0], x[:, 1], style, lw=0.8, label=f"{ds.split} seq {s}")
            q = ds.q[idx[::max(1, len(idx) // 12)]]
            R = quat_to_matrix(q)  # camera-to-world for both layouts (the Cambridge loader conjugates WPQR)
            f = R[:, :, 2] * scale
            p = ds.x[idx[::max(1, len(idx) // 12)]]
            ax.quiver(p[:, 0], p[:, 1], f[:, 0], f[:, 1], angles="xy", scale_units="xy", scale=1, width=0.004)
    ax.set_aspect("equal")
    ax.legend(fontsize=6, loc="upper right")


def trajectory_figure(ind, out, path):
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6), gridspec_kw=dict(width_ratios=[1, 2.2]))
    _topdown(axes[0], ind[0], [(ind[1], "-"), (ind[2], "--")], 0.3)
    axes[0].set_title("indoor room (top view, m): train solid, test dashed", fontsize=9)
    _topdown(axes[1], out[0], [(out[1], "-"), (out[2], "--")], 3.0)
    axes[1].set_xlim(-8, out[0].params["street_length"] + 8)
    axes[1].set_ylim(-16, 16)
    axes[1].set_title("outdoor street (top view, m)", fontsize=9)
    fig.tight_layout()
    _save(fig, path)


if __name__ == "__main__":
    torch.set_num_threads(1)
    si, so = SyntheticScene("indoor", "cpu"), SyntheticScene("outdoor", "cpu")
    ind = (si, si.dataset("train"), si.dataset("test"))
    out = (so, so.dataset("train"), so.dataset("test"))
    frames_figure(ind[1], out[1], HERE / "frames.png")
    trajectory_figure(ind, out, HERE / "trajectory.png")
    print("wrote", HERE / "frames.png", HERE / "trajectory.png")
