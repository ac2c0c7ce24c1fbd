"""The README's figure of the two scene kinds: ``python -m egoflow.data_prep.synthetic.figure OUT.png [--seed S]``.

One pair of each kind at its default size: the shaded first view, pc1 in the image coloured by
depth (moving points outlined in black), and a top view of pc1 and pc2 = pc1 + flow.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from egoflow.base.protocol import MAX_DEPTH_M  # noqa: E402
from egoflow.data_prep.io.files import save_figure  # noqa: E402
from egoflow.data_prep.rigid import rotation_angle_and_translation  # noqa: E402
from egoflow.data_prep.synthetic.pairs import render_pair, synthetic_pair  # noqa: E402
from egoflow.data_prep.synthetic.render import shade  # noqa: E402

KINDS = ("street", "flyingthings")


def scene_figure(out: Path, seed: int = 0, index: int = 0) -> Path:
    fig, axes = plt.subplots(2, 3, figsize=(15, 7.8), gridspec_kw={"width_ratios": [1.15, 1.15, 1]})
    for row, kind in zip(axes, KINDS):
        rendered = render_pair(seed, "train", index, scenes=kind)
        pair = synthetic_pair(seed, "train", index, scenes=kind)
        intr = rendered.intr
        row[0].imshow(shade(rendered.scene.world, rendered.truth.view))
        row[0].set_title(f"--scenes {kind}: first view, {intr.width}x{intr.height}")
        v, u = np.divmod(rendered.chosen, intr.width)
        static = pair.masks["static"]
        depth = pair.pc1[:, 2]
        row[1].scatter(u[~static], v[~static], s=3.0, c="black")
        shown = row[1].scatter(u, v, s=0.6, c=depth, cmap="viridis", vmin=0, vmax=MAX_DEPTH_M)
        row[1].set_xlim(-0.5, intr.width - 0.5)
        row[1].set_ylim(intr.height - 0.5, -0.5)
        row[1].set_aspect("equal")
        row[1].set_title(f"pc1 by depth (m), {len(depth)} points\n"
                         f"moving ones outlined; static share {static.mean():.2f}")
        fig.colorbar(shown, ax=row[1], fraction=0.03)
        pc2 = pair.pc1 + pair.flow
        angle, length = rotation_angle_and_translation(pair.pose)
        row[2].scatter(-pair.pc1[:, 0], pair.pc1[:, 2], s=0.3, c="tab:blue", label="pc1")
        row[2].scatter(-pc2[:, 0], pc2[:, 2], s=0.3, c="tab:orange", label="pc1 + flow")
        row[2].set_xlabel("x right (m)")
        row[2].set_ylabel("depth (m)")
        row[2].set_aspect("equal")
        row[2].set_title(f"top view of pc1 and pc1 + flow\n"
                         f"camera turns {angle:.1f}°, moves {length:.2f} m")
        row[2].legend(loc="upper right", markerscale=12)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, out, dpi=110)
    plt.close(fig)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--index", type=int, default=0)
    args = parser.parse_args()
    print(scene_figure(args.out, args.seed, args.index))


if __name__ == "__main__":
    main()
