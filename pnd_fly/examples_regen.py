"""Regenerate the example outputs: `python -m pnd_fly.examples_regen missions` (`make missions`)
copies the packaged example meshes to examples/ (as `pnd-fly examples -o examples` does) and plans
each into missions/<name>/ (viewpoints, mission, .plan, GeoJSON, KML, CSV) with the paper's
settings (LX3, 8 mm GSD, r = 50, 3 m margin)."""

from __future__ import annotations

import sys
from pathlib import Path

from pnd_fly.actions.plan import plan_to_dir
from pnd_fly.examples import write_examples
from pnd_fly.planner.camera import load_camera
from pnd_fly.planner.pipeline import PlanParams


def main(out: str = "missions") -> None:
    for mesh_path in write_examples("examples"):
        vset, mission = plan_to_dir(
            mesh_path, Path(out) / mesh_path.stem, load_camera("lx3"), PlanParams()
        )
        n = 0 if mission is None else len(mission.sorties)
        print(
            f"{mesh_path.stem}: {len(vset.viewpoints)} viewpoints, {n} sorties -> {Path(out) / mesh_path.stem}"
        )


if __name__ == "__main__":
    main(*sys.argv[1:])
