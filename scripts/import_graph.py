"""docs/DESIGN.md's figure of the packages and their imports: ``python scripts/import_graph.py OUT.png``.

The graph is the one tests/test_imports.py reads from the source with ``ast`` (nothing imported), one box per
node of its ``package_graph``: egoflow.cli, egoflow.data_prep, egoflow.base, each subpackage of egoflow and each of
egoflow's top modules. An arrow runs from a box to each box it imports. Rows are drawn by depth (a box sits
above every box it imports, the bottom row imports nothing of ours), so every arrow points down; the test that no
import runs back up between packages is what keeps it so, and a graph with a circle is refused, not drawn.
"""

from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch  # noqa: E402

from egoflow.data_prep.io.files import save_figure  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
COLOURS = {"egoflow.cli": "#f4c7a1", "egoflow.data_prep": "#b9d7ea", "egoflow.base": "#d5d5d5"}
SUBPACKAGE, TOP_MODULE = "#c8e6c0", "#eef6ea"
BOX_W, BOX_H, ROW_H = 1.7, 0.42, 1.0


def _graph_reader():
    """tests/test_imports.py as a module: the figure draws the graph the test checks, read the same way."""
    spec = importlib.util.spec_from_file_location("test_imports", REPO / "tests" / "test_imports.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def depths(boxes: dict[str, set[str]]) -> dict[str, int]:
    """A box's depth: 0 if it imports none of the others, else one more than the deepest box it imports."""
    found: dict[str, int] = {}

    def depth(box: str) -> int:
        if box not in found:
            found[box] = 1 + max((depth(t) for t in boxes[box]), default=-1)
        return found[box]

    for box in sorted(boxes):
        depth(box)
    return found


def _rows(boxes: dict[str, set[str]]) -> list[list[str]]:
    """Boxes by depth, deepest (the importers) first; within a row ordered by where their imports sit, so arrows
    cross less."""
    level = depths(boxes)
    rows = [sorted(b for b in boxes if level[b] == d) for d in range(max(level.values()) + 1)]
    placed: dict[str, float] = {b: i - (len(rows[0]) - 1) / 2 for i, b in enumerate(rows[0])}
    for row in rows[1:]:
        row.sort(key=lambda b: (sum(placed[t] for t in boxes[b]) / max(len(boxes[b]), 1), b))
        placed.update({b: i - (len(row) - 1) / 2 for i, b in enumerate(row)})
    return rows[::-1]


def _label(box: str) -> str:
    return "egoflow (__init__)" if box == "egoflow" else box.removeprefix("egoflow.")


def _colour(box: str, packages: set[str]) -> str:
    return COLOURS.get(box, SUBPACKAGE if box in packages else TOP_MODULE)


def draw(out: Path) -> Path:
    reader = _graph_reader()
    boxes = reader.package_graph(reader.import_graph())
    circles = reader.cycles(boxes)
    if circles:  # no row order exists; tests/test_imports.py names the same circles
        raise SystemExit("error: imports running back up between packages: "
                         + "; ".join(" -> ".join(c) for c in circles))
    packages = {".".join(m.split(".")[:2]) for m, (_, is_package) in reader._modules().items() if is_package}
    rows = _rows(boxes)
    width = max(len(r) for r in rows) * (BOX_W + 0.35)
    # Odd rows half a box aside, so an arrow that skips rows passes between boxes more often than behind one.
    where = {b: ((i - (len(row) - 1) / 2 + (y % 2) / 2) * (BOX_W + 0.35), -y * ROW_H) for y, row in enumerate(rows)
             for i, b in enumerate(row)}
    fig, ax = plt.subplots(figsize=(max(width, 8) * 0.95, len(rows) * ROW_H * 0.95 + 1.2))
    for box, targets in sorted(boxes.items()):
        x0, y0 = where[box]
        for target in sorted(targets):
            x1, y1 = where[target]
            ax.add_patch(FancyArrowPatch((x0, y0 - BOX_H / 2), (x1, y1 + BOX_H / 2), arrowstyle="-|>",
                                         mutation_scale=9, color="#555555", alpha=0.45, lw=0.8,
                                         connectionstyle="arc3,rad=0.04"))
    for box, (x, y) in where.items():
        ax.add_patch(FancyBboxPatch((x - BOX_W / 2, y - BOX_H / 2), BOX_W, BOX_H, boxstyle="round,pad=0.02",
                                    fc=_colour(box, packages), ec="#333333", lw=0.8, zorder=3))
        ax.text(x, y, _label(box), ha="center", va="center", fontsize=8.5, zorder=4,
                fontweight="bold" if box in COLOURS or box in packages else "normal")
    ax.set_xlim(-width / 2 - 0.2, width / 2 + BOX_W / 2 + 0.2)
    ax.set_ylim(-(len(rows) - 1) * ROW_H - 0.5, 0.5)
    ax.set_axis_off()
    ax.set_title("egoflow's packages (bold: egoflow.cli, egoflow.data_prep, egoflow.base and egoflow's subpackages; "
                 "plain: egoflow's top modules);\nan arrow runs from a package to each package it imports",
                 fontsize=9)
    fig.tight_layout()
    save_figure(fig, out, dpi=110)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python scripts/import_graph.py", description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="the PNG to write (docs/DESIGN.md shows docs/figures/packages.png)")
    print(draw(parser.parse_args(argv).out))


if __name__ == "__main__":
    main()
