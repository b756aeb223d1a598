"""``terramesh`` command line: mesh, check, info, fe, export, report, demo (one module each).

Exit codes: 0 success, 1 mesh invalid / check failed / meshing failed, 2 bad input or usage
(one line on stderr saying what was expected and what was found). Outputs are written
atomically, so an error or Ctrl-C leaves no partial file.
"""

from __future__ import annotations

import errno
import logging
import os
import sys

from terramesh._version import __version__
from terramesh.cli import check, demo, export, fe, info, mesh, report
from terramesh.cli.options import Parser, UsageError
from terramesh.errors import InputError, TerrameshError

EXIT_OK, EXIT_INVALID, EXIT_INPUT = 0, 1, 2
#: 128 + SIGPIPE: the status of a command that a broken pipe's signal ends (`... | head -1`).
EXIT_BROKEN_PIPE = 141
COMMANDS = (mesh, check, info, fe, export, report, demo)


def parser() -> Parser:
    p = Parser(prog="terramesh", description="Real DEM -> validated, tagged, FE-ready tetrahedral mesh of the block under it.")
    p.add_argument("--version", action="version", version=f"terramesh {__version__}")
    sub = p.add_subparsers(dest="command", parser_class=Parser)
    for command in COMMANDS:
        command.add_parser(sub)
    return p


def _logging(verbose: int, quiet: bool):
    level = logging.WARNING if not verbose else (logging.INFO if verbose == 1 else logging.DEBUG)
    if quiet:
        level = logging.ERROR
    root = logging.getLogger("terramesh")
    root.handlers[:] = []
    h = logging.StreamHandler(sys.stderr)
    h.setFormatter(logging.Formatter("terramesh: %(levelname)s: %(message)s"))
    root.addHandler(h)
    root.setLevel(level)
    root.propagate = False
    # GDAL's chatter (rasterio logs it as warnings) only with -v: errors reach us as exceptions.
    gdal = logging.getLogger("rasterio")
    gdal.handlers[:] = [h] if verbose else [logging.NullHandler()]
    gdal.propagate = False


def _sigterm_interrupts():
    """SIGTERM (a scheduler's kill, ``timeout``) ends the run as Ctrl-C does: the temporary
    files are removed and nothing partial is left (only the main thread can set it).
    Returns the previous handler (None off the main thread)."""
    import signal
    import threading

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        return signal.signal(signal.SIGTERM, interrupt)
    return None


def main(argv=None) -> int:
    """Entry point; returns the exit code (the console script passes it to ``sys.exit``)."""
    p = parser()
    try:
        args = p.parse_args(argv)
    except UsageError as exc:
        print(f"terramesh: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    if args.command is None:
        p.print_help(sys.stderr)
        return EXIT_INPUT
    _logging(args.verbose, args.quiet)
    previous = _sigterm_interrupts()
    try:
        return args.handler(args)
    except InputError as exc:
        print(f"terramesh: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except TerrameshError as exc:
        print(f"terramesh: error: {exc}", file=sys.stderr)
        return EXIT_INVALID
    except MemoryError as exc:
        # A resource limit the estimates did not foresee (another process took the memory, or
        # a case they do not model): one line, and — the outputs being transactions — nothing
        # left. Said, never a traceback.
        found = f" ({exc})" if str(exc) else ""
        print(
            f"terramesh: error: expected the memory this run needs, found it exhausted while running{found}; "
            "free memory, coarsen with --spacing, crop with --bbox or use fewer --layers",
            file=sys.stderr,
        )
        return EXIT_INPUT
    except OSError as exc:
        return _os_error(exc)
    except UnicodeEncodeError as exc:
        # A file name with bytes that are not UTF-8 (surrogate escapes from the command line):
        # GDAL, OGR and most writers cannot take it. A user's name, not a bug: one line.
        if not any(0xDC80 <= ord(c) <= 0xDCFF for c in str(exc.object)):
            raise
        shown = str(exc.object).encode("utf-8", "surrogateescape").decode("utf-8", "replace")
        print(f"terramesh: error: expected file names in UTF-8, found '{shown}' with bytes that are not; rename it", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        # (true: every output is written to a temporary and placed only when all are done;
        # the temporaries are removed on the way out)
        print("terramesh: interrupted; no partial output was left", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            import signal

            signal.signal(signal.SIGTERM, previous)


def _os_error(exc: OSError) -> int:
    """The exit code of an OSError that is not a bug, said in one line; any other raised."""
    if isinstance(exc, BrokenPipeError):
        # The reader of the output went away (`terramesh check M | head -1`): nothing more can
        # reach it, and no traceback is due; stdout is pointed at /dev/null so that the exit's
        # flush cannot fail again. Files are placed before the summary is printed: they stay.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    # A full disk or quota while writing: a resource limit, not a bug — one line, and (the
    # outputs being transactions) nothing left.
    if exc.errno not in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
        raise exc
    where = f" writing '{exc.filename}'" if exc.filename else ""
    print(
        f"terramesh: error: expected room for the outputs, found {exc.strerror or exc}{where}; no partial output was left",
        file=sys.stderr,
    )
    return EXIT_INPUT


def entry() -> None:  # pragma: no cover - thin wrapper for the console script
    code = main()
    _leave(code)


def _leave(code: int) -> None:
    """Exit with ``code``. When nothing else runs (no other non-daemon thread, no child
    process), without the interpreter's teardown: freeing a mesh of millions of tets array by
    array and every module took ~0.2 s of a 2 s run. Every file is closed by then (each
    writer's own context manager), and the standard streams and logging are flushed here first."""
    import multiprocessing
    import threading

    others = [t for t in threading.enumerate() if t is not threading.main_thread() and not t.daemon and t.is_alive()]
    if others or multiprocessing.active_children():
        sys.exit(code)
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except BrokenPipeError:  # (the reader went away: the output could not be delivered)
            code = code or EXIT_BROKEN_PIPE
        except (OSError, ValueError):  # (a closed stream: nothing more can reach it)
            code = code or 1
    os._exit(code)


if __name__ == "__main__":  # pragma: no cover
    entry()
