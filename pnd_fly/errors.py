"""The project's typed errors. Library code raises these; only the CLI turns them into a
one-line message and an exit code (2 for bad input, 3 for a vehicle/link failure)."""

from __future__ import annotations

from pathlib import Path


class PndFlyError(Exception):
    """Base class. `path` names the file the problem is in, when there is one."""

    exit_code = 1

    def __init__(self, message: str, path: str | Path | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.path = None if path is None else Path(path)

    def __str__(self) -> str:
        return f"{self.path}: {self.message}" if self.path is not None else self.message


class InputError(PndFlyError):
    """Bad user input: a file that cannot be read, a wrong version, an invalid value."""

    exit_code = 2


class MeshError(InputError):
    """A mesh that cannot be planned on (empty, NaN, degenerate, absurd scale...)."""


class GeorefError(InputError):
    """A georeference that is missing, inconsistent or degenerate."""


class PlanningError(PndFlyError):
    """The planner could not produce a result with the given parameters."""

    exit_code = 2


class VehicleError(PndFlyError):
    """The vehicle or the link failed: no autopilot, refused command, rejected upload."""

    exit_code = 3


class PreflightError(VehicleError):
    """A preflight check refused the flight (home too far, battery too low, limits)."""
