"""pnd-fly: photogrammetric camera network design and flight execution for MAVs.

The installed namespace is `pnd_fly`; the repository folders planner/, georef/, mission/
and sim/ are installed as `pnd_fly.planner`, `pnd_fly.georef`, `pnd_fly.mission` and
`pnd_fly.sim`.
"""

__version__ = "0.1.0"
