"""Example buildings in metres (local frame, z up, ground at z = 0), without floor faces (like a
mesh from a DSM or a reconstruction), shipped as binary PLY files in `pnd_fly/data/`:

- `house()`: a gabled house (8 x 6 m, eaves 4.5 m, ridge 6.5 m) with a gabled wing (3.5 x 3 m),
  roof overhangs of 0.4 m whose undersides face down, and a chimney (54 vertices, 98 faces; 91
  after the planner drops degenerate faces; 12,987 triangles at the paper's subdivision,
  l = 0.4 m).
- `tower()`: a medieval tower (7 x 7 m, 18 m) with a crenellated parapet and a stair turret
  (153 vertices, 288 faces; 61,152 triangles at l = 0.4 m).

The packaged files are the one home of these meshes: `pnd-fly examples -o DIR` copies them
byte for byte, `pnd-fly demo`, `make missions` and the benchmarks read them, so every machine
plans the same geometry as missions/. They were built once from boxes, prisms and a cylinder
with manifold3d booleans; they are not rebuilt, because manifold3d's triangulation differs
between versions (4.0 gives 70 faces for the house), which would change every plan.
"""

from __future__ import annotations

import io
from importlib import resources
from pathlib import Path

import trimesh

from pnd_fly.jsonfile import write_bytes_atomic

EXAMPLES = ("house", "tower")


def example_bytes(name: str) -> bytes:
    """The packaged PLY file of the example `name` (see `EXAMPLES`), as shipped."""
    if name not in EXAMPLES:
        raise ValueError(f"unknown example {name!r} (have {', '.join(EXAMPLES)})")
    return resources.files("pnd_fly").joinpath(f"data/{name}.ply").read_bytes()


def example_mesh(name: str) -> trimesh.Trimesh:
    """An example building by name (see `EXAMPLES`): the packaged file's vertices (m, local
    frame, z up) and faces as they are (not merged or cleaned)."""
    mesh = trimesh.load_mesh(io.BytesIO(example_bytes(name)), file_type="ply", process=False)
    assert isinstance(mesh, trimesh.Trimesh)
    return mesh


def house() -> trimesh.Trimesh:
    """Gabled house (8 x 6 m, eaves 4.5 m, ridge 6.5 m) with a gabled wing (3.5 x 3 m), roof
    overhangs of 0.4 m whose undersides face down, and a chimney."""
    return example_mesh("house")


def tower() -> trimesh.Trimesh:
    """Square tower with crenellations (merlons 1 m wide every 2 m) and a round stair turret."""
    return example_mesh("tower")


def write_example(name: str, path: str | Path) -> Path:
    """Copy the example `name`'s packaged PLY to `path` (atomically); returns the path."""
    return write_bytes_atomic(path, example_bytes(name))


def write_examples(out_dir: str | Path) -> list[Path]:
    """Copy every example to DIR/<name>.ply; returns the paths."""
    return [write_example(name, Path(out_dir) / f"{name}.ply") for name in EXAMPLES]
