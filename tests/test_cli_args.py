"""Command-line parsing: coordinates west of Greenwich or south of the equator are given with a
space after their option, like any other value (`--home -33.8,151.2,10`)."""

from __future__ import annotations

from pathlib import Path

import pytest

from pnd_fly.cli import join_negative_values, main, parse_args


def test_join_touches_only_negative_number_lists() -> None:
    argv = ["sim", "--home", "-33.8,151.2,10", "--udp", "14540", "-v", "--wind", "-3,-2"]
    assert join_negative_values(argv) == [
        "sim", "--home=-33.8,151.2,10", "--udp", "14540", "-v", "--wind=-3,-2"
    ]  # fmt: skip
    assert join_negative_values(["--ground-z", "-2.5"]) == ["--ground-z=-2.5"]  # the same
    # already joined, a short option, a non-number, after "--": unchanged
    for argv in (["--home=-1,2,3"], ["-o", "-1,2"], ["--out", "-x,2"], ["--", "-1,2"]):
        assert join_negative_values(argv) == argv


def test_sim_home() -> None:
    args = parse_args(["sim", "--home", "-33.8,151.2,10"])
    assert args.home == "-33.8,151.2,10"
    args = parse_args(["sim", "--home", "-12.05,-77.04,150"])  # Lima: both negative
    assert args.home == "-12.05,-77.04,150"


def test_sim_home_with_px4() -> None:
    args = parse_args(["sim", "--px4", "/x", "--home", "-33.8,151.2,10"])
    assert args.home == "-33.8,151.2,10" and args.px4 == "/x"


def test_sim_wind() -> None:
    assert parse_args(["sim", "--wind", "-3,2"]).wind == "-3,2"
    assert parse_args(["sim", "--wind", "-3,-2.5"]).wind == "-3,-2.5"


def test_plan_launch_local() -> None:
    args = parse_args(["plan", "m.ply", "-o", "out", "--launch", "-20,25,0"])
    assert args.launch == (-20.0, 25.0, 0.0)
    assert parse_args(["plan", "m.ply", "-o", "o", "--launch", "-20,-25"]).launch == (-20.0, -25.0)


def test_plan_launch_latlon() -> None:
    args = parse_args(["plan", "m.ply", "-o", "out", "--launch-latlon", "-33.8,151.2"])
    assert args.launch_latlon == (-33.8, 151.2)


def test_plan_ground_z() -> None:
    assert parse_args(["plan", "m.ply", "-o", "out", "--ground-z", "-2.5"]).ground_z == -2.5


def test_georef_show_local_and_wgs84() -> None:
    args = parse_args(
        ["georef", "show", "g.json", "--local", "-5,3,0", "--wgs84", "-33.8,-70.6,410"]
    )
    assert args.local == [(-5.0, 3.0, 0.0)] and args.wgs84 == [(-33.8, -70.6, 410.0)]


def test_georef_apply_launch_and_launch_latlon() -> None:
    args = parse_args(["georef", "apply", "v.json", "g.json", "--launch", "-4,-2,0"])
    assert args.launch == (-4.0, -2.0, 0.0)
    args = parse_args(["georef", "apply", "v.json", "g.json", "--launch-latlon", "-33.8,151.2"])
    assert args.launch_latlon == (-33.8, 151.2)


def test_georef_origin_lat_lon() -> None:
    args = parse_args(
        ["georef", "origin", "--lat", "-33.8", "--lon", "-70.6", "--h", "-3", "-o", "g.json"]
    )
    assert (args.lat, args.lon, args.h) == (-33.8, -70.6, -3.0)


def test_sim_runs_in_the_southern_hemisphere(capsys: pytest.CaptureFixture[str]) -> None:
    from pnd_fly.mission.fly.connection import free_udp_port

    port = free_udp_port()
    argv = ["sim", "--udp", str(port), "--home", "-33.8,151.2,10", "--wind", "-3,2"]
    assert main([*argv, "--duration", "0.3", "--speed", "30"]) == 0
    assert "home -33.8000000,151.2000000,10" in capsys.readouterr().out


def test_georef_show_converts_a_negative_local_point(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    g = tmp_path / "g.json"
    argv = ["georef", "origin", "--lat", "-33.8", "--lon", "151.2", "--h", "40", "-o", str(g)]
    assert main(argv) == 0
    assert main(["georef", "show", str(g), "--local", "-5,-3,0"]) == 0
    assert "lat -33.80" in capsys.readouterr().out


def test_plan_refuses_skeleton_with_no_skeleton(capsys) -> None:
    with pytest.raises(SystemExit) as exit_:
        parse_args(["plan", "m.ply", "-o", "o", "--skeleton", "0.5", "--no-skeleton"])
    assert exit_.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err
