"""The ``invstat`` command line.

Each sub-command lives in ``invstat/cli/commands/<name>.py`` with ``HELP`` (one line),
``configure(parser)`` and ``run(args) -> int``; it parses arguments and calls the library (only
heavy optional libraries such as matplotlib are imported lazily, by the library). Errors of the
library become one paragraph on stderr and a documented exit code (no traceback, nothing on
stdout):

====  ==========================================================================
code  meaning
====  ==========================================================================
0     success (status ``optimal``)
1     unexpected internal error (a bug: please report it; ``INVSTAT_DEBUG=1`` shows
      the traceback)
2     bad input: model file, plan, option, unknown criterion, command-line usage, or
      a file that cannot be read or written
3     mechanism: the supports and muscles cannot hold the load
4     infeasible: the criterion's constraints cannot all be met
5     solver failure or iteration limit
6     answer printed but flagged ``optimal_inaccurate`` (residual above tolerance)
130   interrupted (Ctrl-C, SIGINT); output files are written atomically, so none is
      half-written
143   terminated (SIGTERM), handled as SIGINT
====  ==========================================================================

On codes 1-5, 130 and 143 nothing is printed on stdout; the one-paragraph message on stderr starts
with ``invstat: error:``. On 4-6 from a status (not an exception), the result is printed with its
status and the message goes to stderr. Warnings (:class:`~invstat.errors.InvstatWarning`) go to
stderr as ``invstat: warning: ...`` and do not change the exit code. See ``docs/errors.md``.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import os
import signal
import sys
import threading
import tomllib
import warnings
from collections.abc import Iterable, Iterator, Sequence

from invstat import __version__
from invstat.errors import InvstatError, InvstatWarning, OptionError, PlanError, PoseError
from invstat.io import written_files
from invstat.status import EXIT_CODES
from invstat.text import printable

__all__ = ["EXIT_CODES", "add_model_argument", "add_option_argument", "add_param_argument",
           "add_plan_argument", "add_pose_argument", "add_width_argument", "main",
           "parse_assignments", "parse_pose", "report_warnings"]

#: sub-command name -> module under invstat.commands
COMMANDS = {
    "solve": "solve",
    "model": "model",
    "params": "params",
    "criteria": "criteria",
    "calibrate": "calibrate",
    "sweep": "sweep",
    "sensitivity": "sensitivity",
    "study": "study",
    "compare": "compare",
    "capacity": "capacity",
    "mesh": "mesh",
    "show": "show",
    "export": "export", "import": "import_",
    "landmarks": "landmarks",
    "personalise": "personalise",
    "uncertainty": "uncertainty",
}


#: Longest command-line value read as a TOML literal (characters).
MAX_VALUE_CHARS = 10_000


def parse_value(text: str):
    """A command-line value as a TOML literal (``true``, ``3``, ``2.5``, ``"a"``, ``[1, 2]``,
    ``{condyle_right = 0.3}``); anything else is kept as a string.

    Raises
    ------
    OptionError
        For a value longer than :data:`MAX_VALUE_CHARS` or nested too deeply to read.
    """
    if len(text) > MAX_VALUE_CHARS:
        raise OptionError(f"a command-line value of {len(text)} characters is too long (at "
                          f"most {MAX_VALUE_CHARS})")
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
    except RecursionError:
        raise OptionError(f"the value {text[:40]!r}... is nested too deeply to read") from None
    except ValueError:  # an integer of more than 4300 digits
        raise OptionError(f"the value {text[:40]!r}... holds an integer of more than 4300 "
                          "digits, implausibly large") from None


#: The flag each kind of assignment comes from (for messages).
_FLAGS = {"plan": "--plan", "param": "--param", "option": "--option", "pose": "--pose"}


def parse_assignments(items: Sequence[str] | None, what: str, *,
                      numeric: bool = False) -> dict:
    """``["a=1", "b=true"]`` -> ``{"a": 1, "b": True}``.

    Parameters
    ----------
    items : sequence of str
        ``KEY=VALUE`` strings (VALUE a TOML literal).
    what : {"plan", "param", "option"}
        The option they came from (``--plan``, ``--param``, ``--option``), for messages and
        the error class (:class:`~invstat.errors.PlanError` for plans and model parameters).
    numeric : bool
        Every value must be a number (returned as float).

    Raises
    ------
    PlanError or OptionError
        For an item without ``=``, a key given twice or (``numeric``) a value that is not a
        number.
    """
    err = OptionError if what == "option" else PoseError if what == "pose" else PlanError
    flag = _FLAGS.get(what, f"--{what}")
    out: dict = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise err(f"{flag} takes KEY=VALUE, got {item!r}")
        if key in out:
            raise err(f"{flag} {key} is given more than once; give each key once")
        v = parse_value(value.strip())
        if numeric and (isinstance(v, bool) or not isinstance(v, (int, float))):
            raise err(f"{flag} {key}: expected a number, got {value!r}")
        out[key] = _as_float(v) if numeric else v
    return out


def _as_float(v: int | float) -> int | float:
    """A number as a float, or unchanged if no float holds it (``10**400``: the plan and
    parameter checks then refuse it by name)."""
    try:
        return float(v)
    except OverflowError:
        return v


def _assignment(text: str) -> str:
    """argparse ``type`` of a ``KEY=VALUE`` item: checks the form, so that a missing ``=``
    (``--plan dtr 5``) is reported with the sub-command's usage."""
    key, sep, _ = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r} (one word, "
                                         "without spaces around '=')")
    return text


def add_model_argument(parser: argparse.ArgumentParser, default: str = "default") -> None:
    """The shared optional positional ``MODEL`` (a file or a bundled name)."""
    what = ("the bundled default model" if default == "default" else default)
    parser.add_argument("model", nargs="?", default=default,
                        help=f"model file or bundled name (default: {what})")


def add_plan_argument(parser: argparse.ArgumentParser) -> None:
    """The shared ``--plan KEY=VALUE`` option (repeatable)."""
    parser.add_argument("--plan", action="append", metavar="KEY=VALUE", default=[],
                        type=_assignment,
                        help="osteotomy plan entry, repeatable: dtr (mm), drot, yaw_right, "
                             "pitch_right, roll_right, yaw_left, pitch_left, roll_left (deg)")


def add_pose_argument(parser: argparse.ArgumentParser) -> None:
    """The shared ``--pose KEY=VALUE`` jaw pose (repeatable)."""
    parser.add_argument("--pose", action="append", metavar="KEY=VALUE", default=[],
                        type=_assignment,
                        help="jaw pose of the whole mandible, repeatable: open (deg, rotation "
                             "about the intercondylar axis, + = opening), glide (mm, along "
                             "the eminence), gape (mm, incisal opening at infradentale)")


def parse_pose(args) -> dict[str, float]:
    """The ``--pose`` items of parsed arguments as ``{key: float}`` (checked later against
    the model)."""
    return parse_assignments(getattr(args, "pose", None), "pose", numeric=True)


def add_param_argument(parser: argparse.ArgumentParser, *aliases: str,
                       what: str = "model-parameter value") -> None:
    """The shared ``--param NAME=VALUE`` model-parameter override (repeatable).

    The names are those of ``invstat params MODEL`` (dotted, e.g.
    ``muscles.superficial_masseter_right.stiffness``), parsed as numbers exactly like
    ``invstat sweep --param``; the values equal ``params=`` of :func:`invstat.solve`. Read with
    ``parse_assignments(args.param, "param", numeric=True)``.
    """
    parser.add_argument("--param", *aliases, dest="param", action="append",
                        metavar="NAME=VALUE", default=[], type=_assignment,
                        help=f"{what}, repeatable: a model parameter by dotted name, e.g. "
                             "muscles.superficial_masseter_right.stiffness=12 or "
                             "loads.bite_right_first_molar.magnitude=300 (every name with its "
                             "unit and value: `invstat params MODEL`); as params= in Python")


def add_option_argument(parser: argparse.ArgumentParser) -> None:
    """The shared ``--option KEY=VALUE`` criterion option (repeatable, TOML literal values)."""
    parser.add_argument("--option", "-o", action="append", metavar="KEY=VALUE", default=[],
                        type=_assignment,
                        help="criterion option, repeatable; VALUE is a TOML literal, e.g. "
                             "finite=true, p=3, friction={condyle_right=0.3}")


def add_width_argument(parser: argparse.ArgumentParser) -> None:
    """The shared ``--width N`` of commands that print tables."""
    parser.add_argument("--width", type=_positive_int, default=None, metavar="N",
                        help="width of the printed tables in characters (default: the "
                             "terminal's width; full width, never truncated, when the output "
                             "is not a terminal)")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one paragraph, exit 2
        usage = " ".join(self.format_usage().split()).removeprefix("usage: ")
        where = "" if self.prog == "invstat" else f"{self.prog}: "
        sys.stderr.write(f"invstat: error: {where}{message} (usage: {usage}; see "
                         f"`{self.prog} --help`)\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="invstat", description="Optimisation-based inverse statics of the "
                     "human masticatory system.")
    parser.add_argument("--version", action="version", version=f"invstat {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name, module in COMMANDS.items():
        mod = importlib.import_module(f"invstat.cli.commands.{module}")
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        mod.configure(p)
        p.set_defaults(_run=mod.run, _parser=p)
    return parser


def report_warnings(messages: Iterable[str], prefix: str = "") -> None:
    """Write each warning to stderr as ``invstat: warning: [prefix]message`` (one line each,
    control characters escaped)."""
    for w in messages:
        sys.stderr.write(f"invstat: warning: {prefix}{_paragraph(w)}\n")


def _showwarning(message, category, filename, lineno, file=None, line=None):
    if issubclass(category, InvstatWarning):
        report_warnings([str(message)])
    else:  # pragma: no cover - foreign warnings stay quiet unless asked for
        pass


class _StdoutBuffer(io.StringIO):
    """Holds a command's stdout until it succeeds; looks like the real stream to rich."""

    def __init__(self, real):
        super().__init__()
        self._real = real

    def isatty(self) -> bool:
        return bool(getattr(self._real, "isatty", lambda: False)())

    @property  # read-only on every text stream; typeshed declares it a plain attribute
    def encoding(self) -> str:  # type: ignore[override]
        return getattr(self._real, "encoding", None) or "utf-8"


def _paragraph(text: object) -> str:
    """One line of text for stderr: whitespace collapsed, control characters escaped."""
    return printable(" ".join(str(text).split()))


class Interrupted(KeyboardInterrupt):
    """Raised in the main thread when SIGTERM arrives, so that it is handled like SIGINT."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _raise_interrupted(signum, frame):
    # later signals wait until the cleanup of the first is done (a second Ctrl-C would otherwise
    # interrupt the removal of temporary files); SIGKILL still ends the process at once
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    raise Interrupted(signum) if signum != signal.SIGINT else KeyboardInterrupt()


@contextlib.contextmanager
def _signals_as_interrupts() -> Iterator[None]:
    """SIGTERM (and SIGINT) raise an exception in the main thread for the duration, so every
    writer cleans up as for Ctrl-C; the previous handlers are restored afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    for sig in old:
        signal.signal(sig, _raise_interrupted)
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _interrupted_message(exc: KeyboardInterrupt, before: int) -> tuple[str, int]:
    sig = getattr(exc, "signum", signal.SIGINT)
    what = "terminated (SIGTERM)" if sig == signal.SIGTERM else "interrupted"
    done = written_files()[before:]
    if not done:
        said = ("no output was written (files are replaced atomically, so earlier outputs are "
                "intact)")
    else:
        said = (f"only these complete files were written: {', '.join(map(str, done))}; "
                "nothing else was changed")
    return f"invstat: error: {what}; {_paragraph(said)}\n", 128 + int(sig)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``invstat`` command; returns the exit code (see the module table).

    A command's stdout is buffered and written only when it returns normally, so an error never
    leaves partial output on stdout (a command module may set ``STREAM_STDOUT = True`` to write
    directly, e.g. for long outputs; it then must not print before its work is done).
    """
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:  # reported with the sub-command's usage, not the top-level one
        getattr(args, "_parser", parser).error(f"unrecognized arguments: {' '.join(extra)}")
    old = warnings.showwarning
    warnings.showwarning = _showwarning
    module = sys.modules.get(getattr(args._run, "__module__", ""), None)
    real_stdout = sys.stdout
    buffer = None if getattr(module, "STREAM_STDOUT", False) else _StdoutBuffer(real_stdout)
    if buffer is not None:
        sys.stdout = buffer
    code = 1
    before = len(written_files())
    try:
        with _signals_as_interrupts():
            code = int(args._run(args) or 0)
    except InvstatError as exc:
        sys.stderr.write(f"invstat: error: {_paragraph(exc)}\n")
        return exc.exit_code
    except KeyboardInterrupt as exc:
        text, code = _interrupted_message(exc, before)
        sys.stderr.write(text)
        return code
    except OSError as exc:
        where = f" {printable(repr(exc.filename))}" if getattr(exc, "filename", None) else ""
        sys.stderr.write(f"invstat: error: cannot read or write{where}: "
                         f"{_paragraph(exc.strerror or exc)}\n")
        return 2
    except Exception as exc:
        if os.environ.get("INVSTAT_DEBUG"):
            raise
        sys.stderr.write(f"invstat: error: internal error {type(exc).__name__}: "
                         f"{_paragraph(exc)}. This is a bug in invstat or a plug-in; please "
                         "report it with the command line (INVSTAT_DEBUG=1 shows the "
                         "traceback)\n")
        return 1
    finally:
        sys.stdout = real_stdout
        warnings.showwarning = old
    if buffer is not None:
        real_stdout.write(buffer.getvalue())
        real_stdout.flush()
    return code


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
