"""The `rifi` command line (console script rifi = cosim.cli:main).

    rifi build [--python PATH] [--dest DIR] [--robot NAME=PATH.urdf]   build and validate all FMUs
    rifi run SCENARIO [-o RUN.mcap] [--set K=V]... [--quiet] [--no-log]
    rifi theory SCENARIO [--set K=V]... [--json]

Exit status: 0 completed, 1 diverged / failed, 2 bad input (nothing written), 128 + n when
a signal n ended the run (130 SIGINT, 143 SIGTERM, 129 SIGHUP; the log is finished).  A
traceback is shown only with --debug: any other error is one line naming what went wrong.
A signal at any moment is one line too (cosim.signals: main installs its handler first;
docs/cli.md, Signals).

More subcommands plug in without editing this file: a module of cosim/ listed in
EXTENSIONS that defines ``configure(parser)`` (add its arguments) and ``main(args) -> int``
becomes ``rifi NAME``; while the module does not exist the name is listed as not available.
"""

from __future__ import annotations

# only these before main() has installed its signal handlers (cosim.signals.StopSignals):
# every other import is inside the functions, so that a signal at start-up is main's
# (docs/cli.md, Signals)
import atexit
import signal
import sys

from cosim.signals import StopSignals, ignore_in_spawned_worker, say

ignore_in_spawned_worker()  # rifi is the main module its spawned workers import: see there

__all__ = ["main", "EXTENSIONS"]

#: subcommand -> module implementing configure(parser) and main(args) -> int
EXTENSIONS = {
    "bound": "cosim.studies.bound",
    "reproduce": "cosim.reproduce.runner",
    "review": "cosim.review.command",
    "sweep": "cosim.studies.sweep",
    "export-ssp": "cosim.export.ssp",
    "info": "cosim.info",
    "urdf": "cosim.export.urdf",
    "explain-bounds": "cosim.studies.explain_command",
}

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def _cmd_build(args):
    import importlib
    from pathlib import Path
    root = Path(__file__).resolve().parent.parent
    sys.path.insert(0, str(root))
    try:
        build_fmus = importlib.import_module("build_fmus")
    except ImportError as e:
        print(f"rifi build: build_fmus.py not importable from {root}: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.python and not Path(args.python).exists():
        print(f"rifi build: --python {args.python}: no such file", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:                  # the user's robots: checked (plant.robot) before anything is built
        robots = build_fmus.check_robots(build_fmus.parse_robots(args.robot))
    except build_fmus.BuildError as e:
        print(f"rifi build: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    from cosim.output import FMU, FOLDER, LOCK, MANIFEST, check_dir, output_error
    from fmus import MODELS
    dest = check_dir(args.dest or build_fmus.DIST,       # cosim.output's rule: OutputError, exit 2
                     {**{f"{m}.fmu": FMU for m in MODELS}, "manifest.json": MANIFEST,
                      ".build.lock": LOCK, ".native": FOLDER})
    try:                  # build_fmus writes each FMU and the manifest beside it, then renames
        build_fmus.build_all(dest, force=args.force, python=args.python, robots=robots)
    except Exception as e:  # noqa: BLE001 - BuildError and friends: report, exit 1
        err = output_error(e, dest)               # a full disk, a file system turned read-only
        if err is not None:
            raise err from None
        print(f"rifi build: {type(e).__name__}: {e}", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def _progress_factory(quiet):
    if quiet:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None

    def factory(total):
        # delay: the bar only shows on runs longer than about a second
        return tqdm(total=total, unit="step", delay=1.0, leave=False, file=sys.stderr)
    return factory


def _theory_fn():
    """scenario -> the theory record per segment between parameter-changing events
    (cosim.theory.predict.segments), if cosim.theory.predict can be imported (it needs controllers/,
    plant/); a prediction that fails is recorded as unavailable, with the reason."""
    from cosim.theory.record import Unavailable
    try:
        from cosim.theory.predict import predict, segments
    except ImportError as e:
        reason = f"cosim.theory.predict: {e}"   # e is unbound once the except block ends
        return lambda sc: Unavailable(reason=reason)

    def safe(sc):
        try:
            return predict(sc, numerical=False)     # never half a minute before a run
        except Exception as e:  # noqa: BLE001 - the theory record must not stop a run
            return Unavailable(reason=f"{type(e).__name__}: {e}")
    return lambda sc: segments(sc, safe)


def _engine(sc, args, command):
    """The scenario as --engine runs it (cosim/sim/libcosim.py), the note said once on stderr."""
    if args.engine == "rifi":
        return sc
    from cosim.sim.libcosim import engine_scenario
    sc, note = engine_scenario(sc, args.engine)
    if note and not getattr(args, "quiet", False):
        print(f"rifi {command}: {note}", file=sys.stderr)
    return sc


def _add_engine(p, what):
    p.add_argument("--engine", choices=("rifi", "libcosim"), default="rifi",
                   help=f"{what}: rifi's own master (default) or OSP libcosim (libcosimpy), "
                   "which steps every FMU in parallel (Jacobi only: the scenario's "
                   "algorithm = \"jacobi\" run)")


def _cmd_run(args):
    from pathlib import Path
    from cosim.options import load_scenario
    from cosim.sim.master import Master
    from cosim.sim.output import check_target
    if not args.no_log:     # the log writers' zygote imports beside the scenario's loading
        from cosim.log import zygote
        zygote.start()
    sc = _engine(load_scenario(args.scenario, args.set), args, "run")
    master = Master(sc)                        # algebraic loops are refused here
    out = None
    if not args.no_log and sc.log_mcap:
        out = args.output if args.output is not None else \
            Path("runs") / f"{Path(args.scenario).stem}.mcap"
        out = check_target(out, protect=[sc.path])   # before the theory and the FMUs
    from cosim.live.server import command_options    # --live: a port in use is refused here
    live = command_options(args.live, args.host, args.port, out is not None, say)
    # the theory record is computed before any FMU is loaded: the project's controllers/
    # and plant/ are then the modules in sys.modules, not an FMU's bundled copies
    theory = _theory_fn()(sc) if out is not None else None
    if STOP is not None:       # from here a signal is the run's (its log finished), never an
        STOP.interrupted()     # exception in the middle of finishing it (one the theory's
        STOP.hold()            # code swallowed is raised again here: nothing written)
    # no history: memory stays flat in run length, the MCAP file is the record
    res = master.run(out, progress=_progress_factory(args.quiet), theory=theory,
                     history=False, log_process=True, engine=args.engine, live=live,
                     pace=args.real_time)
    late = STOP.take_pending() if STOP is not None else []
    if res.signal is not None or late:   # one line on stderr: which signal, what is written
        name = signal.Signals(res.signal or late[0]).name
        say(f"rifi run: interrupted by {name} at t = {res.t_end:.6g} s; {_written(res)}"
             if res.status == "interrupted" else
             f"rifi run: {name} came as the run ended ({res.status} at t = {res.t_end:.6g} s); "
             f"{_written(res)}")
    elif res.partial is not None:
        from cosim.helpers import status_phrase
        say(f"rifi run: {status_phrase(res.status, res.message)}; the log is not finished, kept as "
             f"{res.partial}")
    if not args.quiet:
        rt = res.realtime_factor
        by = " (OSP libcosim)" if args.engine == "libcosim" else ""
        from cosim.helpers import status_phrase
        print(f"{sc.path.name}{by}: {status_phrase(res.status, res.message)}")
        print(f"  {res.points} points, loop {res.loop_time:.3f} s"
              + (f" ({rt:.1f}x real time)" if rt is not None else "")
              + f", total {res.wall_time:.3f} s"
              + (f", {res.n_messages} messages -> {res.out}" if res.out else ""))
    if res.signal is not None or late:
        return 128 + (res.signal or late[0])
    return EXIT_OK if res.ok else EXIT_FAILED


def _written(res):
    """What a run left: its finished log, the .partial it could not finish, or no log."""
    if res.out is not None:
        return f"the log is finished: {res.out} (status {res.status})"
    if res.partial is not None:
        return f"the log could not be finished, kept as {res.partial}"
    return "no log written"


def _cmd_theory(args):
    import json
    from cosim.options import load_scenario
    sc = _engine(load_scenario(args.scenario, args.set), args, "theory")
    from cosim.sim.master import schedule
    schedule(sc)                               # refuse an algebraic loop here too
    try:
        from cosim.theory.predict import predict
    except ImportError as e:
        print(f"rifi theory: the theory module needs controllers/ and plant/: {e}",
              file=sys.stderr)
        return EXIT_FAILED
    try:
        data = predict(sc)
    except ValueError as e:                    # ControllerError, PlantError: bad values
        print(f"rifi theory: {sc.path}: {type(e).__name__}: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.json:
        print(json.dumps(data.as_dict(), indent=2, default=str))
    else:
        from cosim.theory.text import format_text
        print(format_text(data))
    return EXIT_OK


def _command_of(argv):
    """The subcommand argv names (its first word that is not an option), or None."""
    return next((a for a in argv if not a.startswith("-")), None)


def _parser(command=None):
    """The parser; with ``command`` given, only that extension module is imported (the others
    get a placeholder sub-parser): `rifi run` must not pay for importing review, sweep and
    the rest (they would add to every run's start-up). Without it (`rifi --help`, a typo) every one is imported."""
    import argparse
    import importlib
    import importlib.util
    from cosim.options import add_set
    p = argparse.ArgumentParser(prog="rifi", description="FMI co-simulation of robust "
                                "internal-force impedance control of two PUMA 560 arms")
    p.add_argument("--debug", action="store_true",
                   help="show the Python traceback of an unexpected error")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    b = sub.add_parser("build", help="build and validate all FMUs into fmus/dist/")
    b.add_argument("--python", metavar="PATH", help="the Python interpreter the FMUs start in "
                   "a host that is not Python (default: this one); its environment needs "
                   "numpy, scipy and pin")
    b.add_argument("--dest", metavar="DIR", help="output folder (default fmus/dist)")
    b.add_argument("--force", action="store_true", help="rebuild even if up to date")
    b.add_argument("--robot", action="append", default=[], metavar="NAME=PATH.urdf",
                   help="bundle your robot (PATH.urdf and the PATH.toml beside it, plant/robot.py) "
                        "into the arm FMUs as NAME, for their robot parameter; repeatable")
    b.set_defaults(func=_cmd_build)
    r = sub.add_parser("run", help="one co-simulation, logged to MCAP")
    r.add_argument("scenario", help="scenario TOML file")
    r.add_argument("-o", "--output", metavar="RUN.mcap",
                   help="MCAP file to write (default runs/<scenario>.mcap)")
    add_set(r)
    r.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    r.add_argument("--no-log", action="store_true", help="write no MCAP file")
    _add_engine(r, "what steps the FMUs")
    r.add_argument("--live", action="store_true", help="serve the run's topics over the "
                   "Foxglove WebSocket protocol while it goes on (Foxglove: Open connection, "
                   "ws://localhost:8765); the MCAP is written as usual")
    r.add_argument("--host", default=None, metavar="HOST",
                   help="with --live: the address to listen on (default 127.0.0.1: this "
                   "machine only; 0.0.0.0 for every interface)")
    r.add_argument("--port", type=int, default=None, metavar="N",
                   help="with --live: the port (default 8765; 0: one the system picks)")
    r.add_argument("--real-time", nargs="?", type=float, const=1.0, default=None,
                   metavar="FACTOR", help="pace the run to the wall clock, FACTOR simulated "
                   "seconds a second (default 1; 0.25: slow motion); without it, full speed")
    r.set_defaults(func=_cmd_run)
    t = sub.add_parser("theory", help="predicted eigenvalues and bounds for the scenario")
    t.add_argument("scenario")
    add_set(t)
    t.add_argument("--json", action="store_true", help="print JSON")
    _add_engine(t, "predict for the run of this engine")
    t.set_defaults(func=_cmd_theory)
    for name, module in EXTENSIONS.items():
        if command is not None and command != name:
            sub.add_parser(name, add_help=False)     # not parsed in this process
            continue
        mod, why = None, "not available yet"
        if importlib.util.find_spec(module) is not None:
            try:
                mod = importlib.import_module(module)
                if not (callable(getattr(mod, "configure", None))
                        and callable(getattr(mod, "main", None))):
                    mod, why = None, f"{module} lacks configure(parser) / main(args)"
            except ImportError as e:       # a broken extension must not break `rifi run`
                if STOP is not None:        # (an import a signal stopped is not broken)
                    STOP.interrupted()
                mod, why = None, f"{module}: {e}"
        if mod is not None:
            e = sub.add_parser(name, help=getattr(mod, "HELP", None)
                               or (mod.__doc__ or name).strip().splitlines()[0])
            mod.configure(e)
            e.set_defaults(func=mod.main)
        else:
            e = sub.add_parser(name, help=f"({why})")
            e.set_defaults(func=lambda args, n=name, w=why: _missing(n, w))
    for sp in sub.choices.values():   # `rifi run X --debug` as well as `rifi --debug run X`
        sp.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show the Python traceback of an unexpected error")
    return p


def _missing(name, why):
    if STOP is not None:        # the import was stopped by a signal, not broken
        STOP.interrupted()
    print(f"rifi {name}: {why}", file=sys.stderr)
    return EXIT_BAD_INPUT


#: the signal handler of the command running in this process (main), or None
STOP = None

#: what a command interrupted before it finished has written (the run says more itself)
_WROTE = {"run": "before the first step, nothing written", "theory": "; nothing written",
          "bound": "; nothing written", "sweep": "before any point ran, nothing written"}


def _signal_name(e, stop):
    """The signal behind a KeyboardInterrupt: its message ('SIGTERM'), else the handler's
    first one, else SIGINT (Python's own Ctrl-C)."""
    if str(e) in signal.Signals.__members__:
        return str(e)
    return stop.first.name if stop is not None and stop.first is not None else "SIGINT"


def main(argv=None):
    """Entry point; returns the exit status (see the module docstring)."""
    global STOP
    stop, previous = StopSignals(), STOP
    STOP = stop
    command, started, console = None, False, argv is None
    try:
        stop.install()                  # the very first thing
        if console:                     # registered first, so run last: see its docstring
            atexit.register(stop.end_by_late_signal)
        with stop.deferred():
            # CPython's _decimal (pyarrow, dask and the statistics module import it) cannot be
            # imported again after a signal struck inside its init: the second init prints
            # libmpdec's "mpd_setminalloc: ignoring request ..." on stderr. ~2 ms, imported whole.
            import decimal  # noqa: F401
        argv = sys.argv[1:] if argv is None else list(argv)
        command = _command_of(argv)
        known = command in EXTENSIONS or command in ("build", "run", "theory")
        parser = _parser(command if known else None)
        args = parser.parse_args(argv)
        command, started = args.command, True
        stop.command = command
        stop.status = _dispatch(args)
        if stop.raised and stop.status <= 128:   # its KeyboardInterrupt was swallowed by a
            say(f"rifi {command}: {stop.first.name} came as it ended, its work done "   # library
                 f"(exit status {stop.status} before it)")
            stop.status = 128 + stop.first
        _flush_stdout()                 # here, not at exit: a reader gone is a BrokenPipeError
        return stop.status              # caught below, not "Exception ignored" at exit
    except KeyboardInterrupt as e:      # start-up (imports, parsing), or before any output
        name = _signal_name(e, stop)
        what = _WROTE.get(command, "before it finished") if started else \
            "at start-up, nothing written"
        say(f"rifi{' ' + command if command else ''}: interrupted by {name}"
            f"{'' if what.startswith(';') else ' '}{what}")
        stop.status = 128 + signal.Signals[name]
        return stop.status
    except BrokenPipeError:             # `rifi review X | head -1`: the reader left; quiet,
        _quiet_stdout()                 # with SIGPIPE's status, as Unix tools end
        stop.status = 128 + signal.SIGPIPE
        return stop.status
    finally:
        if console:         # the process ends with this status: a signal from here on (atexit,
            stop.hold()     # FMU clean-up) is only recorded, never a traceback
        else:
            stop.uninstall()
            STOP = previous


def _flush_stdout():
    try:
        sys.stdout.flush()
    except ValueError:                  # closed: nothing to flush
        pass


def _quiet_stdout():
    """stdout onto /dev/null: the interpreter's flush at exit must not report the broken pipe."""
    import os
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.stdout.fileno())
        os.close(fd)
    except (OSError, ValueError):
        pass


def _dispatch(args):
    """The command's function, its errors as one line and the exit status."""
    from cosim.errors import BoundError, FMUError, OutputError, ScenarioError
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        raise
    except BrokenPipeError:
        if _stdout_broken():
            raise
        if STOP is not None:
            STOP.interrupted()
        print(f"rifi {args.command}: BrokenPipeError (--debug shows the traceback)",
              file=sys.stderr)
        return EXIT_FAILED
    except (ScenarioError, OutputError, BoundError, FMUError) as e:   # bad input, nothing
        if STOP is not None:                   # written; FMUError: an FMU that cannot start
            STOP.interrupted()
        print(f"rifi {args.command}: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as e:  # noqa: BLE001 - one line, no traceback, unless --debug
        if STOP is not None:
            STOP.interrupted()
        if getattr(args, "debug", False):
            raise
        print(f"rifi {args.command}: {type(e).__name__}: {e} (--debug shows the traceback)",
              file=sys.stderr)
        return EXIT_FAILED


def _stdout_broken():
    """Whether stdout is a pipe whose reader has gone (poll: POLLERR on the write end)."""
    import select
    try:
        p = select.poll()
        p.register(sys.stdout.fileno(), select.POLLOUT)
        return any(ev & (select.POLLERR | select.POLLHUP) for _, ev in p.poll(0))
    except (OSError, ValueError, AttributeError):
        return False


if __name__ == "__main__":
    sys.exit(main())
