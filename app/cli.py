"""The ``flightnav`` command line (documented in docs/cli.md)."""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import sys
import tempfile
from pathlib import Path

EXIT_USAGE = 2
EXIT_FAILURE = 1
EXIT_ENDED_EARLY = 3  #: the flight ended before its duration (crash, envelope); its file is saved
MAX_SEED = 2**63 - 1  #: seeds are stored as int64 (app.scenario.MAX_SEED)


class UserError(Exception):
    """A problem the user can fix: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, not usage + traceback-looking text
        sys.stderr.write(f"{self.prog}: error: {message} (see '{self.prog} --help')\n")
        raise SystemExit(EXIT_USAGE)

    def parse_args(self, args=None, namespace=None):
        # argparse hands a subcommand's unknown options back to the top parser, whose error
        # would point to 'flightnav --help': report them from the subcommand's parser
        ns, extras = self.parse_known_args(args, namespace)
        if extras:
            parser = getattr(self, "subcommands", {}).get(getattr(ns, "command", None), self)
            parser.error(f"unrecognized arguments: {' '.join(extras)}")
        return ns


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive number of seconds")
    return v


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not 0 <= v <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"{text!r} out of range; seeds are 0 to 2**63 - 1 = {MAX_SEED} (stored as int64)")
    return v


def _interval(text: str) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not START:END in seconds (e.g. 3600:3720)") from None
    if not (0.0 <= a < b and math.isfinite(b)):
        raise argparse.ArgumentTypeError(f"{text!r}: need 0 <= START < END")
    return a, b


def _count(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 1")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="flightnav", description="Pilot-in-the-loop flight simulation for inertial navigation.")
    p.add_argument("--version", action="store_true", help="print the flightnav and JSBSim versions and exit")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)
    p.subcommands = sub.choices  # name -> parser, for the errors of parse_args

    r = sub.add_parser("run", help="fly a scenario headless and save its flight file")
    r.add_argument("scenario", help="scenario file, or the name of a shipped one (see 'flightnav scenarios')")
    r.add_argument("-o", "--output", type=Path, metavar="FILE.h5", help="flight file to write (default: flights/NAME-YYYYmmdd-HHMMSS.h5)")
    r.add_argument("--duration", type=_positive_float, metavar="S",
                   help="override the scenario's duration, s (at least one SINS update: two IMU samples)")
    r.add_argument("--seed", type=_seed, metavar="N", help="override the scenario's master seed (0 to 2**63 - 1)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--force", action="store_true", help="overwrite the output file if it exists")

    i = sub.add_parser("info", help="summarize a flight file")
    i.add_argument("file", type=Path, help="a flight file (.h5)")
    i.add_argument("--json", action="store_true", help="print one JSON object")

    rc = sub.add_parser("recover", help="turn the .part file of a killed run into a valid flight file")
    rc.add_argument("file", type=Path, help="the FILE.h5.part left behind")
    rc.add_argument("-o", "--output", type=Path, metavar="OUT", help="output file (default: FILE.h5; never overwritten)")

    rp = sub.add_parser("replay", help="run a saved flight through the pure SINS and the SINS/BDII filter again, with chosen sensors")
    rp.add_argument("flight", type=Path, help="a flight file written by 'flightnav run' or 'flightnav fly'")
    rp.add_argument("--imu", metavar="PRESET|FILE", help="IMU error model (default: the flight scenario's [sensors] imu)")
    rp.add_argument("--gnss", metavar="PRESET|FILE|off", help="BDII receiver model for the filter and the receiver-alone error (default: the scenario's)")
    rp.add_argument("--baro", metavar="PRESET|FILE|off", help="barometric altimeter model (default: the scenario's)")
    rp.add_argument("--initial-errors", metavar="PRESET|FILE", help="initial navigation errors (default: the scenario's)")
    rp.add_argument("--filter", default="sins-bdii", metavar="sins-bdii|none",
                    help="sins-bdii (default: pure SINS and the SINS/BDII filter) or none (pure SINS)")
    rp.add_argument("--outage", action="append", type=_interval, default=[], metavar="START:END",
                    help="BDII outage from START to END s of flight (repeatable)")
    rp.add_argument("--runs", type=_count, default=1, metavar="N", help="Monte Carlo runs (run 0: the flight's seeds; run i: seed + i)")
    rp.add_argument("--workers", type=_count, default=None, metavar="K",
                    help="with --executor local: worker processes for the runs (default: the CPU count, at most N)")
    rp.add_argument("--executor", default="local", metavar="local|dask://HOST:PORT",
                    help="where the runs execute: local (a process pool here, default) or a Dask scheduler (docs/cluster.md)")
    rp.add_argument("--sensor-states", default="markov", choices=("markov", "random-constant"),
                    help="the filter's gyro/accelerometer error states (default markov)")
    rp.add_argument("--open-loop", action="store_true", help="open-loop (feed-forward) filter instead of closed-loop feedback")
    rp.add_argument("--filter-vertical", default="free", metavar="free|baro",
                    help="the loosely coupled filter's SINS vertical channel: free (default, the paper's: damped by the fixes' "
                         "height) or baro (also the altimeter: for receivers without a fix for long spells)")
    rp.add_argument("--coupling", default="loose", metavar="loose|tight",
                    help="the filter on the receiver's position/velocity fixes (loose, default) or on each satellite's "
                         "pseudorange and rate (tight: a constellation receiver, --gnss bds2-constellation|bds3-constellation)")
    rp.add_argument("--attitude", default="two-sample", metavar="two-sample|single-sample",
                    help="SINS attitude algorithm: two-sample (default) or single-sample")
    rp.add_argument("--vertical", default="baro", metavar="baro|height-aid|free",
                    help="vertical channel: baro (third-order baro loop, default), height-aid (true height) or free")
    rp.add_argument("--baro-tau", type=_positive_float, default=None, metavar="S", help="time constant of the baro loop, s (default 100)")
    rp.add_argument("--seed", type=_seed, metavar="N", help="draw new sensor errors from this master seed (default: the flight's own seeds)")
    rp.add_argument("--summary", type=Path, metavar="FILE.json", help="write the summary JSON here")
    rp.add_argument("--report", type=Path, metavar="DIR", help="write figures and report.md into this directory")
    rp.add_argument("--rrd", type=Path, metavar="FILE.rrd", help="also send the flight to a Rerun recording with the live layout")
    rp.add_argument("--spawn", action="store_true", help="with --rrd: also open the Rerun viewer")
    rp.add_argument("--quiet", action="store_true", help="no progress bar")

    fl = sub.add_parser("fly", help="fly live: joystick or keyboard, HUD window, live SINS and SINS/BDII, Rerun viewer")
    fl.add_argument("--scenario", default="paper", metavar="NAME|FILE",
                    help="start point, aircraft, rates, sensors and seed (default: paper; the duration is unlimited)")
    fl.add_argument("--aircraft", metavar="NAME", help="override the scenario's JSBSim aircraft")
    fl.add_argument("--input", default="auto", metavar="auto|joystick|keyboard|script:FILE",
                    help="who flies: a joystick if connected else the keyboard (auto, default), one of them, or the "
                         "maneuver list or stick table of a scenario FILE")
    fl.add_argument("--rrd", type=Path, metavar="FILE", help="also write the Rerun recording to FILE (.rrd)")
    fl.add_argument("--no-viewer", action="store_true", help="do not spawn the Rerun viewer")
    fl.add_argument("--no-window", action="store_true", help="no HUD window (headless: as fast as possible unless --realtime)")
    fl.add_argument("--duration", type=_positive_float, metavar="S",
                    help="end the flight after S s (default: until Esc; at least one SINS update: two IMU samples)")
    fl.add_argument("--speed", metavar="X", help="initial time acceleration: 1, 2, 4, 8 or max (keys [ and ] change it)")
    fl.add_argument("--realtime", action="store_true", help="headless: pace the flight to the wall clock (at --speed)")
    fl.add_argument("-o", "--output", type=Path, metavar="FILE.h5", help="flight file (default: flights/NAME-YYYYmmdd-HHMMSS.h5)")
    fl.add_argument("--seed", type=_seed, metavar="N", help="override the scenario's master seed (0 to 2**63 - 1)")
    fl.add_argument("--controls", type=Path, metavar="FILE", help="user controls file over assets/controls.toml (docs/controls.md)")
    fl.add_argument("--gnss", metavar="PRESET|FILE", help="the receiver, over the scenario's [sensors] gnss (e.g. bds3-constellation)")
    fl.add_argument("--coupling", default="loose", metavar="loose|tight",
                    help="the live filter on the receiver's fixes (loose, default) or pseudoranges (tight: a constellation receiver)")

    ex = sub.add_parser("export", help="write a flight in a peer tool's format (kf-gins, psins, gnss-ins-sim, csv, kml, gpx) "
                        "with flightnav's sensor errors")
    ex.add_argument("format", metavar="FORMAT", help="kf-gins (KF-GINS text files and kf-gins.yaml), psins (a PSINS .mat), "
                    "gnss-ins-sim (its CSV files), "
                    "csv (one file per group), kml or gpx (the true, SINS and SINS/BDII tracks)")
    ex.add_argument("flight", type=Path, help="a flight file written by 'flightnav run' or 'flightnav fly'")
    ex.add_argument("-o", "--output", type=Path, required=True, metavar="DIR",
                    help="directory to write (new or empty unless --force)")
    ex.add_argument("--imu", metavar="PRESET|FILE", help="IMU error model (default: the flight scenario's [sensors] imu)")
    ex.add_argument("--gnss", metavar="PRESET|FILE", help="BDII receiver model (default: the scenario's)")
    ex.add_argument("--seed", type=_seed, metavar="N",
                    help="draw new sensor errors from this master seed (default: the flight's own seeds)")
    ex.add_argument("--gnss-velocity", action="store_true",
                    help="kf-gins: write the 13-column gnss.txt with velocity N E D and its sigmas")
    ex.add_argument("--force", action="store_true", help="replace DIR if it is not empty")

    im = sub.add_parser("import", help="turn a recorded log (kf-gins, navego, ulog, csv) into a measured flight file")
    im.add_argument("format", metavar="FORMAT", help="kf-gins (KF-GINS IMU/GNSS text, a .nav reference, or its kf-gins.yaml), "
                    "navego (NaveGo .mat with imu, gnss, ref), ulog (a PX4 .ulg), csv (CSV files with a --mapping TOML)")
    im.add_argument("source", type=Path, nargs="+", metavar="SOURCE", help="the log's files (or a directory holding them)")
    im.add_argument("-o", "--output", type=Path, required=True, metavar="FLIGHT.h5", help="the measured flight file to write")
    im.add_argument("--config", type=Path, metavar="FILE",
                    help="kf-gins: its YAML configuration (noise model, initial state); the IMU noise model is kept in the file")
    im.add_argument("--mapping", type=Path, metavar="FILE.toml", help="csv: which column is what, its unit and frame (docs/interop.md)")
    im.add_argument("--imu-rate", type=_positive_float, metavar="HZ",
                    help="the IMU's nominal rate (default: from the median sample interval)")
    im.add_argument("--force", action="store_true", help="replace FLIGHT.h5 if it exists")

    st = sub.add_parser("study", help="run a parameter study (a grid of replays) and write its table and figures")
    st.add_argument("study", metavar="STUDY", help="a study TOML file, or the name of a shipped one (docs/study.md)")
    st.add_argument("-o", "--output", type=Path, metavar="DIR", help="output folder (default: studies/NAME); run again to resume")
    st.add_argument("--executor", default="local", metavar="local|dask://HOST:PORT",
                    help="where the runs execute: local (a process pool here, default) or a Dask scheduler (docs/cluster.md)")
    st.add_argument("--workers", type=_count, default=None, metavar="K",
                    help="with --executor local: worker processes (default: the CPU count, at most the runs)")
    st.add_argument("--cache", type=Path, metavar="DIR", help="where scenario flights are flown on first use (default: DIR/flights)")
    st.add_argument("--quiet", action="store_true", help="no progress bar")

    sub.add_parser("scenarios", help="list the shipped scenarios")
    return p


def _cmd_run(args) -> int:
    from .flightfile import FlightFileError, WriterProcess
    from .run import default_output
    from .scenario import ScenarioError, load_scenario

    try:
        sc = load_scenario(args.scenario)
        if args.duration is not None and args.duration < 2.0 / sc.rates.imu_hz:
            shortest = 2.0 / sc.rates.imu_hz
            raise UserError(f"--duration {args.duration:g}: shorter than one SINS update (two IMU samples, "
                            f"{shortest:g} s at {sc.rates.imu_hz} Hz); give --duration {shortest:g} or more")
        sc = sc.with_overrides(duration_s=args.duration, seed=args.seed)
    except ScenarioError as e:
        raise UserError(str(e)) from None
    out = args.output or default_output(sc.name)
    if out.is_dir():
        raise UserError(f"output {out} is a directory; name a file in it, e.g. -o {out / (sc.name + '.h5')}")
    if out.suffix not in (".h5", ".hdf5"):
        raise UserError(f"output {out}: use a .h5 file name")
    if out.exists() and not args.force:
        raise UserError(f"output {out} exists; choose another name with -o or pass --force")
    # the file writer's child first, before numba loads in this process: its interpreter and
    # h5py start on the other core meanwhile, so the flight never waits for it
    try:
        process = WriterProcess(out)
    except FlightFileError as e:
        raise UserError(str(e)) from None
    try:
        from flightnav.flightmodel.aircraft import AircraftError

        from .compilenote import first_compile_note
        from .run import fly_scenario

        with first_compile_note("run"):
            path, (reason, detail), stats = fly_scenario(sc, out, progress=not args.quiet, overwrite=args.force,
                                                         writer_process=process)
    except (AircraftError, FlightFileError) as e:
        raise UserError(str(e)) from None
    finally:
        process.cancel()  # a child the flight never took (it failed to start)
    rtf = stats["sim_s"] / stats["wall_s"] if stats["wall_s"] > 0 else float("inf")
    print(
        f"flightnav: saved {path}: {sc.aircraft}, {stats['sim_s']:.1f} s flown ({reason}{': ' + detail if detail else ''}), "
        f"{stats['wall_s']:.1f} s wall, {rtf:.0f}x real time"
    )
    if path != out:  # a file appeared at -o while flying: kept, and the flight saved beside it
        raise UserError(f"output {out} appeared while flying and was not overwritten (no --force); "
                        f"the flight is saved as {path} instead: move it where you want it")
    if reason == "duration":
        return 0
    return 130 if reason == "interrupted" else EXIT_ENDED_EARLY


def _cmd_info(args) -> int:
    from .flightfile import FlightFileError, info

    try:
        d = info(args.file)
    except FlightFileError as e:
        raise UserError(str(e)) from None
    if args.json:
        print(json.dumps(d, default=float))
        return 0
    s = d["start"]
    head = f"{args.file}: flightnav flight file, format {d['format_version']}, {'complete' if d.get('complete') else 'recovered (incomplete)'}"
    if d.get("imu_kind") == "measured":
        lines = [
            head + f", measured (imported from {d.get('source_format')})",
            f"  duration   {d['duration_s']:.1f} s   IMU {d['imu_rate_hz']:g} Hz   samples {d['samples']}   created {d.get('created_utc', '')}",
            f"  gnss       {d['gnss_fixes']} fixes   baro {d['baro_samples']} heights   reference {d['reference'] or 'none'}",
            f"  file size  {d['file_size_bytes'] / 1e6:.1f} MB   events {d.get('events', 0)}",
        ]
        print("\n".join(lines))
        return 0
    lines = [
        head,
        f"  scenario   {d.get('scenario_name', '')}   aircraft {d['aircraft']}   created {d.get('created_utc', '')}",
        f"  duration   {d['duration_s']:.1f} s   end: {d['end_reason']}" + (f" ({d['end_detail']})" if d.get("end_detail") else ""),
        f"  rates      sim {d['sim_rate_hz']} Hz, IMU {d['imu_rate_hz']} Hz   samples {d['samples']}",
        f"  start      {s['lat_deg']:.6f} deg, {s['lon_deg']:.6f} deg, {s['alt_m']:.1f} m, heading {s['heading_deg']:.1f} deg, {s['airspeed_m_s']:.1f} m/s",
    ]
    if "file_size_bytes" in d:
        lines.append(f"  file size  {d['file_size_bytes'] / 1e6:.1f} MB   events {d.get('events', 0)}")
    print("\n".join(lines))
    return 0


def _cmd_recover(args) -> int:
    from .flightfile import FlightFileError, recover

    try:
        out = recover(args.file, args.output)
    except FlightFileError as e:
        raise UserError(str(e)) from None
    print(f"flightnav: recovered {out}")
    return 0


def _check_writable(flag: str, path: Path, folder: Path) -> None:
    """Refuse ``flag path`` now, not after the replay, unless files can be made in ``folder``
    (or, if it does not exist yet, in its nearest existing ancestor, where it will be created)."""
    probe = folder
    try:
        while not probe.exists():
            probe = probe.parent
    except OSError as e:
        raise UserError(f"{flag} {path}: cannot check {probe} ({e.strerror or e}); choose another path") from None
    if not probe.is_dir():
        raise UserError(f"{flag} {path}: {probe} is not a folder; choose a path in a writable folder")
    try:
        fd, name = tempfile.mkstemp(prefix=".flightnav-probe-", dir=probe)
        os.close(fd)
        os.unlink(name)
    except OSError as e:
        raise UserError(f"{flag} {path}: cannot write in {probe} ({e.strerror or e}); "
                        "choose a path in a writable folder") from None


def _is_measured(path: Path) -> bool:
    """Whether ``path`` is a readable measured flight (False for anything else: the command says why later)."""
    from .flightfile import FlightFileError, open_flight

    try:
        with open_flight(path) as fl:
            return fl.measured
    except FlightFileError:
        return False


def _cmd_replay(args) -> int:
    import shlex

    from .executors import ExecutorError, parse_spec
    from .progress import ProgressBar
    from .replay import ReplayError, ReplaySettings, format_line, replay, write_report, write_summary

    try:
        kind, _ = parse_spec(args.executor)
    except ExecutorError as e:
        raise UserError(str(e)) from None
    if kind != "local" and args.workers is not None:
        raise UserError(f"--workers {args.workers} sizes the local pool; with --executor {args.executor} the cluster's "
                        "workers run the runs: leave --workers out (start more with 'dask worker ... --nworkers K')")
    if args.summary is not None and args.summary.suffix != ".json":
        raise UserError(f"--summary {args.summary}: use a .json file name")
    if args.summary is not None:
        if args.summary.is_dir():
            raise UserError(f"--summary {args.summary}: is a folder; name a .json file")
        _check_writable("--summary", args.summary, args.summary.parent)
    if args.report is not None and args.report.exists() and not args.report.is_dir():
        raise UserError(f"--report {args.report}: exists and is not a directory; name a directory")
    if args.report is not None:  # the report is built beside DIR and moved in whole
        _check_writable("--report", args.report, args.report.parent)
        if args.report.is_dir():
            _check_writable("--report", args.report, args.report)
        from .replay import check_report_dir  # new, empty or a previous report only

        try:
            check_report_dir(args.report)
        except ReplayError as e:
            raise UserError(str(e)) from None
    if args.rrd is not None and args.rrd.suffix != ".rrd":
        raise UserError(f"--rrd {args.rrd}: use a .rrd file name")
    if args.spawn and args.rrd is None:
        raise UserError("--spawn needs --rrd FILE.rrd")
    if args.rrd is not None and _is_measured(args.flight):
        raise UserError(f"--rrd: {args.flight} is a measured flight: the Rerun recording re-runs a simulated flight's "
                        "live navigation; leave --rrd out (the report has the figures)")
    settings = ReplaySettings(imu=args.imu, gnss=args.gnss, baro=args.baro, initial_errors=args.initial_errors,
                              filter=args.filter, seed=args.seed, attitude=args.attitude, vertical=args.vertical,
                              outages=list(args.outage), runs=args.runs,
                              workers=args.workers or min(args.runs, os.cpu_count() or 1),
                              sensor_model=args.sensor_states, feedback=not args.open_loop, coupling=args.coupling,
                              filter_vertical=args.filter_vertical)
    if args.baro_tau is not None:
        settings.baro_tau_s = args.baro_tau
    bar = ProgressBar(enabled=not args.quiet, what="replay")
    try:
        try:
            result = replay(args.flight, settings, progress=bar.update, executor=args.executor)
        finally:
            bar.done()
    except ReplayError as e:
        raise UserError(str(e)) from None
    print(f"flightnav: replayed {args.flight}: {format_line(result)}")
    if result.summary["settings"].get("outages_from_events"):
        print(f"flightnav: BDII outages from the flight's events: {result.summary['settings']['outages_s']}")
    try:
        if args.summary is not None:
            print(f"flightnav: summary {write_summary(result, args.summary)}")
        if args.report is not None:
            command = "flightnav " + " ".join(shlex.quote(a) for a in args.argv)
            print(f"flightnav: report {write_report(result, args.report, command)}")
    except ReplayError as e:
        raise UserError(str(e)) from None
    if args.rrd is not None:
        from .live import view_flight

        try:
            v = view_flight(args.flight, rrd=args.rrd, spawn=args.spawn, outages=settings.outages or None,
                            log=lambda m: print(f"flightnav: {m}"))
        except Exception as e:  # the viewer is optional: say why in one line
            raise UserError(f"--rrd {args.rrd}: {str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
        print(f"flightnav: recording {v.get('rrd') or args.rrd}")
    return 0


def _cmd_fly(args) -> int:
    from .flightfile import FlightFileError
    from .live import FlyOptions, FlySession, LiveError, parse_speed

    out = args.output
    if out is not None:
        if out.is_dir():
            raise UserError(f"output {out} is a directory; name a file in it, e.g. -o {out / 'flight.h5'}")
        if out.suffix not in (".h5", ".hdf5"):
            raise UserError(f"output {out}: use a .h5 file name")
        if out.exists():
            raise UserError(f"output {out} exists; choose another name with -o (fly never overwrites a flight)")
    if args.rrd is not None and args.rrd.suffix != ".rrd":
        raise UserError(f"--rrd {args.rrd}: use a .rrd file name")
    if args.speed is not None:
        try:
            parse_speed(args.speed)
        except ValueError as e:
            raise UserError(str(e)) from None
    opts = FlyOptions(scenario=args.scenario, aircraft=args.aircraft, input=args.input, rrd=args.rrd,
                      viewer=not args.no_viewer, window=not args.no_window, duration_s=args.duration, speed=args.speed,
                      realtime=args.realtime, output=out, seed=args.seed, controls=args.controls, gnss=args.gnss,
                      coupling=args.coupling)
    try:
        session = FlySession(opts)
        return session.run()
    except (LiveError, FlightFileError) as e:
        raise UserError(str(e)) from None


def _cmd_export(args) -> int:
    import shlex

    from .interop import EXPORTERS, ExportError, export

    if args.format not in EXPORTERS:
        raise UserError(f"export format {args.format!r}: allowed: {', '.join(EXPORTERS)}")
    if args.output.exists() and not args.output.is_dir():
        raise UserError(f"-o {args.output}: exists and is not a directory; name a directory")
    _check_writable("-o", args.output, args.output.parent)
    try:
        files = export(args.format, args.flight, args.output, imu=args.imu, gnss=args.gnss, seed=args.seed, force=args.force,
                       gnss_velocity=args.gnss_velocity, command="flightnav " + " ".join(shlex.quote(a) for a in args.argv))
    except ExportError as e:
        raise UserError(str(e)) from None
    print(f"flightnav: exported {args.flight} as {args.format} into {args.output}: {', '.join(f.name for f in files)}")
    return 0


def _cmd_import(args) -> int:
    from .interop.common import LogError
    from .interop.importers import IMPORTERS, import_log, summary_lines

    if args.format not in IMPORTERS:
        raise UserError(f"import format {args.format!r}: allowed: {', '.join(IMPORTERS)}")
    if args.output.is_dir():
        raise UserError(f"-o {args.output}: is a directory; give a file name such as flight.h5")
    _check_writable("-o", args.output, args.output.parent)
    try:
        path, log = import_log(args.format, args.source, args.output, config=args.config, mapping=args.mapping,
                               rate_hz=args.imu_rate, force=args.force)
    except LogError as e:
        raise UserError(str(e)) from None
    print(f"flightnav: imported {', '.join(str(s) for s in args.source)} ({args.format}) into {path}")
    for line in summary_lines(log):
        print(f"  {line}")
    return 0


def _cmd_study(args) -> int:
    from .executors import ExecutorError, parse_spec
    from .progress import ProgressBar
    from .study import StudyError, load_study, run_study, summary_table

    try:
        kind, _ = parse_spec(args.executor)
    except ExecutorError as e:
        raise UserError(str(e)) from None
    if kind != "local" and args.workers is not None:
        raise UserError(f"--workers {args.workers} sizes the local pool; with --executor {args.executor} the cluster's "
                        "workers run the runs: leave --workers out (start more with 'dask worker ... --nworkers K')")
    try:
        study = load_study(args.study)
    except StudyError as e:
        raise UserError(str(e)) from None
    out = args.output or Path("studies") / study.name
    if out.exists() and not out.is_dir():
        raise UserError(f"--output {out}: exists and is not a directory; name a directory")
    n_runs = len(study.runs)
    workers = args.workers or max(1, min(n_runs, os.cpu_count() or 1))
    bar = ProgressBar(enabled=not args.quiet, what="study")
    try:
        try:
            outcome = run_study(study, out, executor=args.executor, workers=workers, cache=args.cache,
                                progress=bar.update, log=lambda m: sys.stderr.write(f"flightnav: {m}\n"))
        finally:
            bar.done()
    except StudyError as e:
        raise UserError(str(e)) from None
    except KeyboardInterrupt:
        sys.stderr.write(f"flightnav: interrupted: the runs done are in {out / 'runs.csv'}; "
                         "run the same command again to resume\n")
        return 130
    print(f"flightnav: study {study.name}: {len(outcome.rows)} of {n_runs} runs in the table "
          f"({outcome.resumed} resumed, {outcome.ran} run now, {len(outcome.failed)} failed)")
    for r in summary_table(outcome.rows):
        if r["outage_length_s"] is not None and r["outage_end_horizontal_error_m"] is not None:
            coupling = "" if r["coupling"] == "loose" else f", {r['coupling']} coupling"
            print(f"flightnav:   {r['imu']}{coupling}, {r['outage_length_s']:g} s outage: horizontal error at its end "
                  f"{r['outage_end_horizontal_error_m']:.1f} m (filter 3-sigma {r['outage_end_3sigma_m']:.1f} m), "
                  f"median of {r['runs']} runs")
    print(f"flightnav: table {outcome.csv}" + (f" and {outcome.parquet}" if outcome.parquet else ""))
    for f in outcome.figures:
        print(f"flightnav: figure {f}")
    if outcome.failed:
        raise UserError(f"{len(outcome.failed)} run(s) failed (first: cell {outcome.failed[0]['cell']} seed "
                        f"{outcome.failed[0]['seed']}: {outcome.failed[0]['error']}); run the same command again to retry them")
    return 0


def _cmd_scenarios(args) -> int:
    from .scenario import list_scenarios, load_scenario

    for name in list_scenarios():
        try:
            sc = load_scenario(name)
            print(f"{name:20s} {sc.aircraft:8s} {sc.duration_s:8.0f} s  {sc.description}")
        except Exception as e:  # a broken shipped file should not hide the others
            print(f"{name:20s} (unreadable: {e})")
    return 0


def main(argv=None) -> int:
    os.environ.setdefault("JSBSIM_DEBUG", "0")
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    args.argv = argv
    if args.version:
        from flightnav.flightmodel.aircraft import jsbsim_version

        from .seeds import flightnav_version

        print(f"flightnav {flightnav_version()} (JSBSim {jsbsim_version()})")
        return 0
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    handler = {"run": _cmd_run, "info": _cmd_info, "recover": _cmd_recover, "replay": _cmd_replay, "scenarios": _cmd_scenarios,
               "fly": _cmd_fly, "export": _cmd_export, "import": _cmd_import, "study": _cmd_study}[args.command]
    try:
        if args.command in ("run", "replay", "fly", "export", "import", "study"):
            from .numba_start import preload_cython_blas

            preload_cython_blas()  # before numba's first kernel: it would import scipy.linalg for nothing
        if args.command in ("replay", "fly", "export", "import", "study"):  # a line on stderr if numba compiles
            from .compilenote import first_compile_note  # (app.compilenote; `run` enters it itself)

            with first_compile_note(args.command):
                return handler(args)
        return handler(args)
    except UserError as e:
        sys.stderr.write(f"flightnav: error: {e}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        sys.stderr.write("flightnav: interrupted\n")
        return 130


def _quiet_on_closed_stdout(main_fn):
    """``flightnav info F | head -1``: when the reader of stdout goes away, stop quietly (no
    BrokenPipeError traceback), with exit status 1, as the Python documentation recommends."""

    @functools.wraps(main_fn)
    def wrapper(argv=None) -> int:
        try:
            code = main_fn(argv)
            sys.stdout.flush()  # a closed pipe shows here, not in Python's flush at exit
            return code
        except BrokenPipeError:
            # Python flushes stdout again at exit: point it at devnull so that cannot fail
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            return EXIT_FAILURE

    return wrapper


main = _quiet_on_closed_stdout(main)


if __name__ == "__main__":
    raise SystemExit(main())
