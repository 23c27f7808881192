"""The `shotsim` command line: one entry point, one subcommand per job.

    shotsim tunnel   --out FILE ...   write a synthetic tunnel mesh (docs/design.md §10)
    shotsim simulate --out DIR ...    simulate one trajectory on a mesh and write its results
    shotsim sweep grid --out DIR ...  run a parameter grid into a resumable Parquet dataset (docs/design.md §7)

Error contract (every subcommand): bad input (a mesh, a parameter, a file, a flag: shotsim.errors.InputError,
OSError, argparse's usage errors) prints exactly one line `shotsim: error: <message>` to stderr and exits 2,
never a traceback. Anything else (a bug: say a ValueError of NumPy or of our own code) prints one line
`shotsim: internal error: <type>: <message> (...)` and exits 1; SHOTSIM_DEBUG=1 adds the traceback.

Heavy modules (jax, trimesh, matplotlib) are imported inside the subcommand functions only, and the flags of a
subcommand are only built when that subcommand is on the command line, so `shotsim --help` stays fast.
"""
from __future__ import annotations

import argparse
import atexit
import importlib
import logging
import os
import re
import sys
import threading
import traceback

from shotsim.errors import InputError
from shotsim_cli import runtime

PROG = "shotsim"

# name -> (module under shotsim_cli, one-line help). Later subcommands (sweep, results, plan, send, robot)
# register here: the module provides add_arguments(parser) and run(args) -> int.
COMMANDS = {
    "tunnel": ("tunnel_cmd", "write a synthetic tunnel mesh (standard profile, seeded overbreak)"),
    "simulate": ("simulate_cmd", "simulate one spray trajectory on a mesh and write its results"),
    "sweep": ("sweep_cmd", "parameter sweeps into a Parquet dataset (sweep grid: a preset or TOML grid)"),
    "results": ("results_cmd", "analyse sweep datasets: best set under constraints, plots, HTML report"),
    "plan": ("plan_cmd", "plan a reachable, collision-checked joint path on the mesh and export it (JSON/CSV/RAPID)"),
    "send": ("send_cmd", "send a plan's joint targets to the robot controller in acknowledged batches"),
    "robot": ("robot_cmd", "robot tools: robot emulate (a virtual controller that executes and logs)"),
    "view": ("view_cmd", "write an interactive 3-D page of a simulate, sections, executed or measure result"),
    "mesh": ("mesh_cmd", "mesh tools: mesh prepare (a scan to a near-uniform tunnel mesh), mesh check"),
    "scan": ("scan_cmd", "scan tools: scan synth (a synthetic laser-scan pair, before and after a layer)"),
    "measure": ("measure_cmd", "measure the sprayed layer from a before and an after scan"),
    "calibrate": ("calibrate_cmd", "fit the spray model to a measured layer and an executed run (model.json)"),
    "touchup": ("touchup_cmd", "plan a second pass over the thin patches of a measured layer"),
}

_LOG_NAMES = ("shotsim", "shotsim_cli", "planner", "results", "sweeps", "robot_link")


class UsageError(Exception):
    """A command-line usage error (argparse), reported as one line and exit code 2."""

    def __init__(self, message: str, prog: str):
        super().__init__(message)
        self.prog = prog


class HelpFormatter(argparse.HelpFormatter):
    """One way to state a default in every help text: a trailing "(default: X)". Rewrites the older forms
    "(default X)", "(...; default X)", "...; default X" and a choice marked "(default)"."""

    def _expand_help(self, action):
        text = super()._expand_help(action)
        if "(default)" in text and action.default not in (None, argparse.SUPPRESS):
            text = text.replace(" (default)", "") + f" (default: {action.default})"
        text = re.sub(r"\(default (?!:)", "(default: ", text)
        m = re.search(r"[;,]\s*default:?\s+(?!.*[;,]\s*default\b)(.*)$", text)
        if m:
            tail = m.group(1)
            if tail.endswith(")") and tail.count(")") == tail.count("(") + 1:      # "(...; default X)"
                text = f"{text[:m.start()]}) (default: {tail[:-1]})"
            elif tail.count(")") == tail.count("("):                               # "...; default X"
                text = f"{text[:m.start()]} (default: {tail})"
        return text


class _Parser(argparse.ArgumentParser):
    def __init__(self, *a, **kw):
        kw.setdefault("formatter_class", HelpFormatter)
        super().__init__(*a, **kw)

    def error(self, message):            # argparse would print the usage block too: keep it to one line
        raise UsageError(message, self.prog)


def _subparsers(p: argparse.ArgumentParser):
    """p and every parser under it (nested subcommands such as `sweep grid`)."""
    yield p
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            for c in a.choices.values():
                yield from _subparsers(c)


def add_verbose(p: argparse.ArgumentParser) -> None:
    """`-v` after the subcommand too (default SUPPRESS: it never overwrites a `-v` given before it)."""
    for q in _subparsers(p):
        if "-v" not in q._option_string_actions:
            q.add_argument("-v", "--verbose", action="count", default=argparse.SUPPRESS,
                           help="more log output on stderr (repeat for more)")


class _StderrHandler(logging.Handler):
    """Log records as `shotsim: warning: ...` lines on the current sys.stderr (found at emit time, so
    in-process callers that swap sys.stderr see them)."""

    def emit(self, record):
        try:
            sys.stderr.write(f"{PROG}: {record.levelname.lower()}: {one_line(record.getMessage())}\n")
        except Exception:  # pragma: no cover - logging must never raise
            self.handleError(record)


_handler = _StderrHandler()


def setup_logging(verbose: int) -> None:
    level = logging.INFO if verbose else logging.WARNING
    for name in _LOG_NAMES:
        lg = logging.getLogger(name)
        if _handler not in lg.handlers:
            lg.addHandler(_handler)
        lg.setLevel(level)
    logging.getLogger("jax").setLevel(logging.INFO if verbose > 1 else logging.ERROR)


def one_line(msg: str) -> str:
    """Collapse a message onto one line."""
    return re.sub(r"\s*\n\s*", " ", str(msg)).strip()


def error_message(exc: BaseException) -> str:
    """The user-facing text of a bad-input exception, one line."""
    if isinstance(exc, OSError) and getattr(exc, "strerror", None):
        fn = exc.filename if exc.filename is not None else ""
        msg = f"{fn}: {exc.strerror}" if fn != "" else exc.strerror
    else:
        msg = str(exc)
    if isinstance(exc, KeyError) and msg.startswith("'"):
        msg = msg.strip("'")
    return one_line(msg) or type(exc).__name__


def build_parser(argv) -> _Parser:
    """The argument parser; only the subcommand named in argv gets its full set of flags."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        ver = version("shotsim")
    except PackageNotFoundError:  # pragma: no cover - running from a plain checkout
        ver = "unknown"
    parser = _Parser(prog=PROG, description="Robotic shotcrete planning: spray-deposition simulation, sweeps, "
                     "result analysis, robot path planning.", allow_abbrev=False)
    parser.add_argument("--version", action="version", version=f"{PROG} {ver}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output on stderr")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    chosen = next((a for a in argv if not a.startswith("-")), None)
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text, allow_abbrev=False)
        if name == chosen:
            importlib.import_module(f"shotsim_cli.{module}").add_arguments(p)
            add_verbose(p)
    return parser


def _run(argv, compile_cache: bool = False) -> int:
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    setup_logging(args.verbose)
    if args.command is None:
        raise UsageError(f"missing command (one of {', '.join(COMMANDS)})", PROG)
    if compile_cache:
        runtime.enable_compile_cache()
    module = importlib.import_module(f"shotsim_cli.{COMMANDS[args.command][0]}")
    return int(module.run(args) or 0)


def guarded(fn, *a, **kw) -> int:
    """Call fn and turn every exception into the CLI's one-line error contract; returns the exit code."""
    debug = runtime.debug()
    try:
        return int(fn(*a, **kw) or 0)
    except SystemExit as e:                       # --help, --version
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    except UsageError as e:
        print(f"{PROG}: error: {one_line(e)} (see '{e.prog} --help')", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except (InputError, OSError) as e:            # ParamError, MeshError, DatasetError, ...: shotsim.errors
        if debug:
            traceback.print_exc()
        print(f"{PROG}: error: {error_message(e)}", file=sys.stderr)
        return 2
    except Exception as e:                        # a bug of ours (or of a library we call), not the user's input
        if debug:
            traceback.print_exc()
        print(internal_error_line(e), file=sys.stderr)
        return 1


def internal_error_line(exc: BaseException) -> str:
    """The one line of an unexpected exception: it is an internal error, and how to get its traceback."""
    return (f"{PROG}: internal error: {type(exc).__name__}: {one_line(exc) or '(no message)'} "
            f"(a bug in shotsim, not in your input: rerun with SHOTSIM_DEBUG=1 for the traceback)")


def main(argv=None) -> int:
    """The command line on argv (default sys.argv[1:]); returns the exit code (the console script, `console`,
    then ends the process with it; in-process callers get it).
    The runtime settings (shotsim_cli.runtime.apply: XLA's options before jax loads, the cache directory, the
    size ladder) apply to every call; only the console script (argv None) turns on the persistent compilation
    cache: an in-process caller's jax configuration is its own."""
    from_console = argv is None
    argv = list(sys.argv[1:] if argv is None else argv)
    return guarded(_apply_and_run, argv, from_console)


def _apply_and_run(argv, console: bool) -> int:
    runtime.apply()                                # InputError for a bad SHOTSIM_SIZE_LADDER: one line, exit 2
    return _run(argv, console)


def console() -> None:
    """The `shotsim` console script (and `python -m shotsim_cli.main`): main() on sys.argv, then end_process."""
    end_process(main())


def end_process(code: int) -> None:
    """End the process with exit status `code` as a normal exit would, less the interpreter's teardown (freeing
    every module and object one by one: about half a second once jax has run, paid after the command's work
    is done and written): the atexit handlers run (logging's flush, multiprocessing's children), stdout and
    stderr are flushed, then os._exit. Where another non-daemon thread is still alive (a normal exit would
    wait for it) it is a normal exit, sys.exit(code)."""
    others = [t for t in threading.enumerate() if t is not threading.main_thread() and not t.daemon]
    if any(t.is_alive() for t in others):
        sys.exit(code)
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):             # a closed pipe (`shotsim ... | head`): as Python's own exit
            code = code or 120
    os._exit(code)


if __name__ == "__main__":  # pragma: no cover
    console()
