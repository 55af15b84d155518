"""Make the head's two lip cages: `head_lower_lip_cage.obj` (the lower lip and chin) and `head_upper_lip_cage.obj`.

Each is a box from inside the face (x = BACK) to in front of it (x = FRONT) and across the mouth past its
corners and the jaw's width (y = -HALF_WIDTH .. HALF_WIDTH), cut in two at y = 0: 12 vertices, 20 triangles,
closed and convex (so its mean-value coordinates are positive). The lower one runs from under the chin up to
the mouth's line (z = CHIN .. MOUTH), the upper one from the mouth's line to under the nose (z = MOUTH .. NOSE):
the two meet along the mouth, where the lips part. Vertex numbers, as head.yaml's `cages:` block names them (the
file's order, from 0):

    0-5    the bottom ring      6-11   the top ring
    in each ring: 0, 3 (6, 9) the right end (y < 0), 1, 4 (7, 10) the middle, 2, 5 (8, 11) the left end;
    0-2 (6-8) at the back (x = BACK), 3-5 (9-11) in front.

So the lower cage's top ring ends 6, 9 and 8, 11 and the upper cage's bottom ring ends 0, 3 and 2, 5 are the mouth's
corners. Run it again to remake the files exactly:

    .venv/bin/python configs/rigs/make_head_lips_cage.py     # writes both beside this script
"""

from __future__ import annotations

import sys
from pathlib import Path

#: The head's world frame at rest (head.yaml): x forward out of the face, y to its left, z up; metres.
BACK, FRONT = 0.036, 0.085
CHIN, MOUTH, NOSE = 0.014, 0.0605, 0.085
#: Past the mouth's corners (2.6 cm) and the jaw's sides (4 cm), so the seam between their weights is inside.
HALF_WIDTH = 0.046
CAGES = {"head_lower_lip_cage.obj": (CHIN, MOUTH), "head_upper_lip_cage.obj": (MOUTH, NOSE)}


def cage(bottom: float, top: float):
    """(vertices, faces) of one box cage, faces counter-clockwise seen from outside."""
    vertices = [(x, y, z) for z in (bottom, top) for x in (BACK, FRONT) for y in (-HALF_WIDTH, 0.0, HALF_WIDTH)]

    def at(z, x, y):  # index of the vertex at level z (0, 1), depth x (0, 1), column y (0, 1, 2)
        return 6 * z + 3 * x + y

    quads = []
    for y in (0, 1):  # the four long sides, each two quads
        quads.append((at(0, 0, y), at(0, 0, y + 1), at(0, 1, y + 1), at(0, 1, y)))  # bottom, seen from below
        quads.append((at(1, 0, y), at(1, 1, y), at(1, 1, y + 1), at(1, 0, y + 1)))  # top
        quads.append((at(0, 1, y), at(0, 1, y + 1), at(1, 1, y + 1), at(1, 1, y)))  # front
        quads.append((at(0, 0, y), at(1, 0, y), at(1, 0, y + 1), at(0, 0, y + 1)))  # back
    quads.append((at(0, 0, 0), at(0, 1, 0), at(1, 1, 0), at(1, 0, 0)))  # right end (y < 0)
    quads.append((at(0, 0, 2), at(1, 0, 2), at(1, 1, 2), at(0, 1, 2)))  # left end
    faces = [tri for a, b, c, d in quads for tri in ((a, b, c), (a, c, d))]
    return vertices, faces


def write_obj(out: Path, vertices, faces) -> None:
    lines = [f"# {out.name}: made by make_head_lips_cage.py; metres, the head's rest pose"]
    lines += [f"v {x:.4f} {y:.4f} {z:.4f}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    out.write_text("\n".join(lines) + "\n")
    print(f"wrote {out}: {len(vertices)} vertices, {len(faces)} triangles")


def main(folder: Path) -> None:
    for name, (bottom, top) in CAGES.items():
        write_obj(folder / name, *cage(bottom, top))


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).parent)
