"""The ``posture-align`` command line.

Exit codes: 0 success, 2 bad input (configuration, file, expression, stroke),
3 an infeasible problem, 1 an unexpected failure, 130 Ctrl-C, 143 SIGTERM. Each
command is a module of :mod:`studies.commands`.
"""

from __future__ import annotations

import argparse
import errno
import sys
import warnings
from collections.abc import Sequence
from typing import Any

from posture_align.errors import ConfigError, InfeasibleError, PostureAlignError

# Imported by main, inside its Ctrl-C guard: studies.commands loads every command module.
EXIT_FAILURE, EXIT_USAGE, EXIT_INFEASIBLE, EXIT_INTERRUPTED = 1, 2, 3, 130


class _Version(argparse.Action):
    """``--version``: looked up only when asked, so ``--help`` stays fast."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kwargs: object) -> None:
        super().__init__(option_strings, dest, nargs=0, help="print the version and exit")

    def __call__(self, parser: argparse.ArgumentParser, *args: object, **kwargs: object) -> None:
        from posture_align.version import version

        print(f"posture-align {version()}")
        parser.exit()


#: Errors of writing an output that are the environment's, not a bug (exit 2, one line).
_WRITE_ERRNOS = frozenset({errno.ENOSPC, errno.EFBIG, errno.EDQUOT, errno.EROFS, errno.EACCES})


#: The documentation page of each command (in :func:`docs_dir`), beside config.md.
COMMAND_DOCS = {
    "inverse-dynamics": "commands.md", "compare": "commands.md", "plan": "commands.md",
    "study": "study.md", "verify": "verify.md", "align": "align.md",
}


def docs_dir() -> str:
    """Where this installation's documentation is: the ``docs`` folder shipped in the package.

    ``studies/docs`` (package data, the repository's ``docs/``), so a pip-installed
    user has the same pages as a clone.
    """
    from importlib import resources

    return str(resources.files("studies") / "docs")


def _docs_epilog(page: str | None) -> str:
    """The help's pointer to the documentation: ``page`` (None: every page) and config.md."""
    folder = docs_dir()
    if page is None:
        return (
            f"Documentation: {folder}/ (commands.md what each command writes; config.md "
            "every key of a case file; model.md, study.md, verify.md, align.md, api.md)."
        )
    extra = "" if page == "config.md" else f"; every key of a case file: {folder}/config.md"
    return f"Documentation: {folder}/{page}{extra}."


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every command; each one's help names its documentation."""
    from studies.commands import COMMANDS

    parser = argparse.ArgumentParser(
        prog="posture-align",
        description="Inverse dynamics, force allocation and planning for redundantly actuated "
        "posture alignment mechanisms (PS-PPS-2PPPS preset 'wang2023').",
        epilog="Exit codes: 0 ok, 2 bad input, 3 infeasible. " + _docs_epilog(None),
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    parser.add_argument("--version", action=_Version)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for command in COMMANDS:
        command.register(sub)
    for name, command_parser in sub.choices.items():
        # -v after the command too (posture-align study x.toml -v); SUPPRESS: not given
        # there, the subparser leaves the one before the command as it was
        command_parser.add_argument(
            "-v",
            "--verbose",
            action="store_true",
            default=argparse.SUPPRESS,
            help="log progress details (also before the command)",
        )
        page = _docs_epilog(COMMAND_DOCS.get(name, "config.md"))
        command_parser.epilog = (
            f"{command_parser.epilog} {page}" if command_parser.epilog else page
        )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code.

    A Ctrl-C anywhere (parsing, loading, computing, writing, printing) ends
    with one line, ``interrupted`` and what became of the outputs, and exit
    130 — never a traceback. (Python itself may then end the process by
    SIGINT, which a shell also reports as 130.) A SIGTERM does the same, with
    exit 143 (:mod:`studies.interrupt`).
    """
    from studies import invocation
    from studies.interrupt import exit_code, sigterm_as_interrupt

    invocation.record(sys.argv[1:] if argv is None else argv)  # what the outputs record
    previous, stdout = sys.unraisablehook, sys.stdout
    sys.unraisablehook = _redeliver_interrupt
    sys.stdout = _PipeTolerant(stdout)
    try:
        with sigterm_as_interrupt():
            try:
                return _main(argv)
            except KeyboardInterrupt as exc:
                note = str(exc)
                print("interrupted" + (f": {note}" if note else ""), file=sys.stderr)
                return exit_code()
            except Exception as exc:
                if not _from_interrupt(exc):
                    raise
                # a Ctrl-C Python wrapped in another error: during an import, a class's
                # __set_name__ makes it "RuntimeError: Error calling __set_name__"
                print("interrupted", file=sys.stderr)
                return exit_code()
    finally:
        invocation.record(None)
        sys.stdout.flush()  # through the wrapper: a closed pipe cannot fail the exit's flush
        sys.unraisablehook, sys.stdout = previous, stdout


class _PipeTolerant:
    """Standard output that a reader closing it early (``| head``) cannot break.

    What a command prints on standard output is for the person reading it;
    the files it writes are the results. A ``BrokenPipeError`` from a print
    would abort the command half-way (a ``compare`` then discarded its staged
    files): the stream's file descriptor is pointed at the null device
    instead, and the command goes on, its exit code unchanged.
    """

    def __init__(self, stream: Any) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        try:
            return int(self._stream.write(text))
        except BrokenPipeError:
            self._to_null()
            return len(text)

    def flush(self) -> None:
        try:
            self._stream.flush()
        except BrokenPipeError:
            self._to_null()

    def _to_null(self) -> None:
        import os

        try:
            fd = self._stream.fileno()
        except (AttributeError, OSError, ValueError):  # not a file (a test's capture)
            return
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, fd)
        os.close(null)
        try:  # what the stream still holds goes to the null device now
            self._stream.flush()
        except OSError:
            pass

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


def _from_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` was raised because of a KeyboardInterrupt (its cause or context)."""
    seen: set[int] = set()
    cause: BaseException | None = exc
    while cause is not None and id(cause) not in seen:
        if isinstance(cause, KeyboardInterrupt):
            return True
        seen.add(id(cause))
        cause = cause.__cause__ or cause.__context__
    return False


def _redeliver_interrupt(unraisable: Any) -> None:
    """A Ctrl-C that lands in a callback Python cannot raise from is re-sent to the run.

    (An import's module-lock callback, a finaliser: Python would print
    "Exception ignored ... KeyboardInterrupt" with a traceback and carry on.)
    """
    if unraisable.exc_type is not None and issubclass(unraisable.exc_type, KeyboardInterrupt):
        import _thread

        _thread.interrupt_main()
        return
    sys.__unraisablehook__(unraisable)


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from studies.log_format import configure

    configure(args.verbose)
    if not args.verbose:
        # Dask's own notices (its dashboard port taken by another cluster on this
        # machine, ...) are warnings, not log lines: hidden unless -v as well.
        warnings.filterwarnings("ignore", category=UserWarning, module=r"distributed(\.|$)")
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    out = getattr(args, "out", None)
    if isinstance(out, str) and not out.strip():  # Path("") would be the current folder
        print(f"error: --out: expected a folder, got {out!r}", file=sys.stderr)
        return EXIT_USAGE
    from studies.malloc_tuning import tune  # here, not at import: --help never loads ctypes

    tune()  # large arrays kept in the heap between calls (studies/malloc_tuning.py)
    try:
        if isinstance(getattr(args, "case", None), str):
            from studies.entry import resolve_case

            # a shipped example's name becomes its file here, so every command takes the
            # base of relative paths (a log, point files) from the file's folder
            args.case = str(resolve_case(args.case))
        return int(args.func(args))
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except InfeasibleError as exc:
        print(f"infeasible: {exc}", file=sys.stderr)
        return EXIT_INFEASIBLE
    except PostureAlignError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except OSError as exc:
        if exc.errno not in _WRITE_ERRNOS:
            raise
        # The machine, not the computation: a full disk, a file-size limit, a folder
        # that became read-only. The output set is left as it was (studies.outset).
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"error: cannot write {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
