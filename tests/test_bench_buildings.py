"""The quality suite's buildings are the committed meshes (bench/meshes/), the same everywhere."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from buildings import BUILDINGS, BUILT, MESHES


@pytest.mark.parametrize("name", sorted(BUILT))
def test_bench_building_is_the_committed_mesh(name: str) -> None:
    mesh = BUILDINGS[name]()
    raw = (MESHES / f"{name}.ply").read_bytes()
    assert mesh.export(file_type="ply") == raw  # loaded as built: nothing merged or cleaned
    assert mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-9)  # ground at z = 0
    floor = (mesh.face_normals[:, 2] < -0.99) & (mesh.triangles_center[:, 2] < 1e-6)
    assert not floor.any()  # like a DSM mesh: no floor faces
    assert np.all(mesh.area_faces > 0)
