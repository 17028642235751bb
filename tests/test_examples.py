"""The example meshes are the packaged files (pnd_fly/data/), the same bytes on every machine:
`pnd-fly examples` and `pnd-fly demo` copy them, `examples.house()` / `tower()` load them, the
shipped missions/ were planned from them, and a non-editable wheel carries them."""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import trimesh

from pnd_fly import examples
from pnd_fly.cli import main
from pnd_fly.planner.mesh import load_mesh

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "pnd_fly" / "data"
# Changing a packaged mesh changes every plan made from it: regenerate missions/ with it
# (`make missions`) and update these.
SHA256 = {
    "house": "d3c10071e8bf6a5d224381ccf1e067c9d81fd2855c29f754653484e8b1d1aad3",
    "tower": "9160bedb8f17f34a545b4d2d9374f8c308a7acdc4f8ee8ee66740a48522f60a2",
}
COUNTS = {"house": (54, 98), "tower": (153, 288)}  # vertices, faces


@pytest.mark.parametrize("name", examples.EXAMPLES)
def test_packaged_mesh_is_the_committed_file(name: str) -> None:
    data = examples.example_bytes(name)
    assert data == (DATA / f"{name}.ply").read_bytes()
    assert hashlib.sha256(data).hexdigest() == SHA256[name]
    mesh = examples.example_mesh(name)
    assert (len(mesh.vertices), len(mesh.faces)) == COUNTS[name]
    assert mesh.bounds[0, 2] == 0.0 and mesh.bounds[1, 2] > 6.0  # metres, z up, on the ground
    # loaded as stored: nothing merged or dropped, so every caller plans the file's geometry
    raw = trimesh.load_mesh(DATA / f"{name}.ply", process=False)
    assert np.array_equal(mesh.faces, raw.faces) and np.array_equal(mesh.vertices, raw.vertices)
    assert np.array_equal(getattr(examples, name)().faces, mesh.faces)


def test_unknown_example_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown example 'barn'"):
        examples.example_bytes("barn")


def test_examples_command_writes_the_packaged_bytes(tmp_path: Path, capsys) -> None:
    out = tmp_path / "ex"
    out.mkdir()
    (out / "house.ply").write_bytes(b"an older, different house")
    assert main(["examples", "-o", str(out)]) == 0
    printed = capsys.readouterr().out.split()
    assert printed == [str(out / "house.ply"), str(out / "tower.ply")]
    for name in examples.EXAMPLES:
        assert (out / f"{name}.ply").read_bytes() == (DATA / f"{name}.ply").read_bytes()
    assert sorted(p.name for p in out.iterdir()) == ["house.ply", "tower.ply"]  # no temp files


def test_demo_plans_the_packaged_mesh(tmp_path: Path, monkeypatch) -> None:
    """`pnd-fly demo` writes the packaged bytes as its mesh (stopped right after that)."""
    from pnd_fly.actions import plan

    class Stop(Exception):
        pass

    def stop(mesh_path, *args, **kwargs):
        assert Path(mesh_path).read_bytes() == (DATA / "tower.ply").read_bytes()
        raise Stop

    monkeypatch.setattr(plan, "plan_to_dir", stop)
    with pytest.raises(Stop):
        main(["demo", "--example", "tower", "-o", str(tmp_path / "demo")])


@pytest.mark.parametrize("name", examples.EXAMPLES)
def test_shipped_missions_were_planned_from_the_packaged_mesh(name: str) -> None:
    planned = trimesh.load_mesh(ROOT / "missions" / name / "mesh.ply", process=False)
    mesh, _ = load_mesh(DATA / f"{name}.ply")  # as `pnd-fly plan` cleans it
    assert np.array_equal(planned.faces, mesh.faces)
    assert np.allclose(planned.vertices, mesh.vertices, rtol=0, atol=1e-6)


def test_wheel_contains_the_example_meshes(tmp_path: Path) -> None:
    """A non-editable install has the meshes: build a wheel of a copy of the sources (so no
    build/ folder is left in the repository) and look inside."""
    src = tmp_path / "src"
    junk = shutil.ignore_patterns("__pycache__", "*.egg-info")
    for folder in ("pnd_fly", "planner", "georef", "path", "mission", "sim"):
        shutil.copytree(ROOT / folder, src / folder, ignore=junk)
    for file in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / file, src / file)
    cmd = [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(tmp_path / "w")]
    res = subprocess.run([*cmd, str(src)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    (wheel,) = (tmp_path / "w").glob("pnd_fly-*.whl")
    with zipfile.ZipFile(wheel) as zf:
        for name in examples.EXAMPLES:
            assert zf.read(f"pnd_fly/data/{name}.ply") == (DATA / f"{name}.ply").read_bytes()
        assert "pnd_fly/planner/presets/lx3.json" in zf.namelist()
