"""`pnd-fly sim`: run the built-in PX4-like simulated vehicle, or a real PX4 SITL (--px4 DIR)."""

from __future__ import annotations

import argparse
import contextlib
from pathlib import Path

from pnd_fly.errors import InputError

HELP = "run a simulated PX4-like vehicle (MAVLink over UDP), or PX4 SITL with --px4 DIR"
API_PORT_OFFSET = 40  # PX4 instance 0 sends its API link from 14580 to 14540


def _floats(text: str, n: int, what: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"{what} must be {n} comma-separated numbers, got {text!r}") from None
    if len(values) != n:
        raise InputError(f"{what} must be {n} comma-separated numbers, got {text!r}")
    return values


def _params(entries: list[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for entry in entries:
        name, sep, value = entry.partition("=")
        if not sep:
            raise InputError(f"--param must be NAME=VALUE, got {entry!r}")
        try:
            out[name.strip().upper()] = float(value)
        except ValueError:
            raise InputError(f"--param {name}: not a number: {value!r}") from None
    return out


# Launch point of the example house as `pnd-fly plan examples/house.ply` places it (the
# shipped missions/house/mission.json; tests/test_readme_flow.py keeps the two together), so
# that the README's flow passes the executor's home check with the defaults.
EXAMPLE_HOME = (47.0706964, 15.4392386, 353.0)  # lat_deg, lon_deg, alt_amsl_m
PX4_API_PORT = 14540  # PX4 instance i sends its API link to 14540 + i


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--udp", type=int, default=None, metavar="PORT",
        help="UDP port of the ground station / API to send to (default 14540, like PX4; with "
        "--px4: 14540 + instance)",
    )  # fmt: skip
    parser.add_argument(
        "--speed", type=float, default=None,
        help="speed factor (default 20; with --px4 5, PX4_SIM_SPEED_FACTOR)",
    )  # fmt: skip
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--home", default=None, metavar="LAT,LON,ALT",
        help="launch point: degrees and metres AMSL (default: the example house's launch "
        f"point, {','.join(f'{v:g}' for v in EXAMPLE_HOME)})",
    )  # fmt: skip
    where.add_argument(
        "--mission", default=None, metavar="DIR",
        help="take home from the launch point of this mission folder (`pnd-fly plan -o DIR`)",
    )  # fmt: skip
    parser.add_argument(
        "--faults", default=None, metavar="SPEC",
        help="faults, e.g. 'link_loss@60:10,gps_degrade@30:20,battery_low@120,"
        "reject_upload,upload_timeout,camera_fail:3,mission_refusal' (docs/formats/sim.md)",
    )  # fmt: skip
    parser.add_argument("--wind", default="0,0", metavar="N,E", help="steady wind, m/s")
    parser.add_argument("--gust", type=float, default=0.0, help="gust standard deviation, m/s")
    parser.add_argument(
        "--no-gps-error", action="store_true", help="perfect position estimate (no GPS error)"
    )
    parser.add_argument(
        "--param", action="append", default=[], metavar="NAME=VALUE",
        help="set a PX4 parameter at boot (repeatable)",
    )  # fmt: skip
    parser.add_argument(
        "--duration", type=float, default=None, metavar="S",
        help="stop after S wall-clock seconds (default: run until interrupted)",
    )  # fmt: skip
    parser.add_argument(
        "--px4", default=None, metavar="DIR",
        help="run PX4 SITL (SIH quadrotor, headless) from this PX4-Autopilot build instead, "
        "with a MAVLink camera on its camera link (UDP 14030)",
    )  # fmt: skip
    parser.add_argument(
        "--instance", type=int, default=None,
        help="PX4 instance (--px4 only; default: --udp minus 14540, else 0)",
    )  # fmt: skip
    parser.add_argument(
        "--trigger", choices=("camera", "px4"), default="camera",
        help="--px4 only: who takes the photos: 'camera' (default) a MAVLink camera on PX4's "
        "camera link, PX4 booted with TRIG_MODE=0; 'px4' PX4's own camera trigger "
        "(TRIG_MODE=4), logged in the .ulg's camera_capture topic",
    )  # fmt: skip


def home_from_mission(mission_dir: Path) -> tuple[float, float, float]:
    """(lat_deg, lon_deg, alt_amsl_m) of the launch point of a mission folder (AMSL height:
    the example's when the mission's georef knows none)."""
    from pnd_fly.mission.missionfile import Mission

    path = mission_dir / "mission.json" if mission_dir.is_dir() else mission_dir
    m = Mission.load(path)
    alt = EXAMPLE_HOME[2] if m.launch_alt_amsl_m is None else float(m.launch_alt_amsl_m)
    return (float(m.launch_lat_deg), float(m.launch_lon_deg), alt)


def _home(args: argparse.Namespace) -> tuple[tuple[float, float, float], str]:
    """The vehicle's home and where it came from (for the start-up line)."""
    if args.mission is not None:
        return home_from_mission(Path(args.mission)), f"launch point of {args.mission}"
    if args.home is not None:
        lat, lon, alt = _floats(args.home, 3, "--home")
        return (lat, lon, alt), "--home"
    return EXAMPLE_HOME, "default: the example house's launch point"


def px4_instance(udp: int | None, instance: int | None) -> int:
    """The PX4 instance that sends its API link to `udp` (InputError if none can)."""
    if instance is None:
        instance = 0 if udp is None else udp - PX4_API_PORT
    if instance < 0 or (udp is not None and udp != PX4_API_PORT + instance):
        raise InputError(
            f"PX4 instance {max(instance, 0)} sends its API link to UDP "
            f"{PX4_API_PORT + max(instance, 0)}, not {udp}: give --udp 14540+N or --instance N"
        )
    return instance


def _check_numbers(args: argparse.Namespace) -> None:
    import math

    if args.speed is not None and not (math.isfinite(args.speed) and args.speed > 0):
        raise InputError(f"--speed must be a finite number > 0, got {args.speed}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise InputError(f"--duration must be a finite number of seconds > 0, got {args.duration}")
    if args.udp is not None and not 1 <= args.udp <= 65535 - API_PORT_OFFSET:
        raise InputError(f"--udp must be a UDP port 1..{65535 - API_PORT_OFFSET}, got {args.udp}")


def run(args: argparse.Namespace) -> int:
    import asyncio

    home, home_source = _home(args)
    wind = _floats(args.wind, 2, "--wind")
    _check_numbers(args)
    params = _params(args.param)
    if args.px4 is not None:
        return _run_px4(Path(args.px4), home, home_source, args, params)

    from pnd_fly.sim import Faults, SimConfig, SimVehicle

    port = PX4_API_PORT if args.udp is None else args.udp
    speed = 20.0 if args.speed is None else args.speed
    config = SimConfig(
        gcs_port=port,
        local_port=port + API_PORT_OFFSET,  # as PX4 (14540 <- 14580): one vehicle per port
        speed=speed,
        seed=args.seed,
        home=home,
        faults=Faults.parse(args.faults),
        wind_ne_mps=(wind[0], wind[1]),
        gust_sigma_mps=args.gust,
        gps_error=not args.no_gps_error,
        params=params,
    )

    async def main() -> int:
        with StopSignals() as stop:
            return await fly(stop)

    async def fly(stop: StopSignals) -> int:
        async with SimVehicle(config) as sim:
            print(
                f"pnd-fly sim: PX4-like vehicle, home {home[0]:.7f},{home[1]:.7f},{home[2]:g} "
                f"({home_source}), sending to 127.0.0.1:{port} from port {sim.local_port}, "
                f"speed {speed:g}x (connect with udpin://0.0.0.0:{port}; Ctrl-C to stop)",
                flush=True,
            )
            return await stop.wait(args.duration)

    return asyncio.run(main())


class StopSignals:
    """While entered (inside a running event loop): SIGINT, SIGTERM and SIGHUP set `stopped`
    instead of ending the process, so that the caller's clean-up (stopping PX4) runs."""

    def __init__(self) -> None:
        import asyncio
        import signal

        self.signals = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
        self.stopped = asyncio.Event()
        self.signum: int | None = None

    def __enter__(self) -> StopSignals:
        import asyncio

        loop = asyncio.get_running_loop()
        for sig in self.signals:
            loop.add_signal_handler(sig, self._on_signal, sig)
        return self

    def __exit__(self, *exc: object) -> None:
        import asyncio

        loop = asyncio.get_running_loop()
        for sig in self.signals:
            loop.remove_signal_handler(sig)

    def _on_signal(self, sig: int) -> None:
        import signal

        first = self.signum is None
        if first:
            self.signum = sig
        self.stopped.set()
        if first:  # stdout may be gone (SIGHUP of a closed terminal)
            with contextlib.suppress(OSError):
                print(f"pnd-fly sim: {signal.Signals(sig).name}: stopping", flush=True)

    @property
    def exit_code(self) -> int:
        """128 + the signal's number after a signal, else 0."""
        return 0 if self.signum is None else 128 + self.signum

    async def wait(self, duration_s: float | None) -> int:
        """Until a signal (or `duration_s` wall seconds); the exit code."""
        import asyncio

        # no timeout without --duration: a simulator runs until it is stopped
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self.stopped.wait(), duration_s)
        return self.exit_code


def _run_px4(
    px4_dir: Path,
    home: tuple[float, float, float],
    home_source: str,
    args: argparse.Namespace,
    params: dict[str, float],
) -> int:
    import asyncio

    from pnd_fly.sim.camera import Px4Camera
    from pnd_fly.sim.px4 import (
        TRIGGER_PARAMS,
        Px4Config,
        Px4Sitl,
        check_instance_free,
        check_px4_dir,
    )

    check_px4_dir(px4_dir)
    instance = px4_instance(args.udp, args.instance)
    check_instance_free(instance)
    speed = 5.0 if args.speed is None else args.speed
    boot = {**TRIGGER_PARAMS[args.trigger], **params}
    cfg = Px4Config(px4_dir, home, speed, instance, boot)

    async def main() -> int:
        with StopSignals() as stop:
            camera = None
            if args.trigger == "camera":
                camera = Px4Camera(cfg.camera_port, system_id=cfg.instance + 1)
                await camera.start()
            sitl = Px4Sitl(cfg)
            try:
                sitl.start()
                ready = asyncio.ensure_future(asyncio.to_thread(sitl.wait_ready, 120.0))
                stopped = asyncio.ensure_future(stop.stopped.wait())
                await asyncio.wait({ready, stopped}, return_when=asyncio.FIRST_COMPLETED)
                stopped.cancel()
                if stop.signum is not None:  # a signal during boot
                    return stop.exit_code
                ready.result()
                who = (
                    f"camera on {cfg.camera_port} (TRIG_MODE=0)"
                    if camera is not None
                    else "PX4 triggers the camera (TRIG_MODE=4)"
                )
                print(
                    f"pnd-fly sim: PX4 SITL (pid {sitl.pid}) ready, home {home[0]:.7f},"
                    f"{home[1]:.7f},{home[2]:g} ({home_source}), API link on UDP "
                    f"{cfg.api_port}, {who}, speed {speed:g}x; .ulg logs in {cfg.log_dir} "
                    "(Ctrl-C to stop)",
                    flush=True,
                )
                return await stop.wait(args.duration)
            finally:
                sitl.stop()
                if camera is not None:
                    await camera.stop()

    return asyncio.run(main())
