"""Shared command-line plumbing: the exception -> exit-code handler and option helpers."""

from __future__ import annotations

import contextlib
import functools
import sys
import warnings
from collections.abc import Callable, Iterator
from typing import Annotated, Any, Optional, TypeVar

import typer

from playmap.errors import InputError, PlaymapNote

F = TypeVar("F", bound=Callable[..., Any])

#: ``--scheduler``, shared by every command that farms work out with Dask.
SchedulerOption = Annotated[
    Optional[str],  # noqa: UP045 - typer reads the annotation at run time (py3.10)
    typer.Option(
        "--scheduler",
        help="Address of an existing Dask scheduler (tcp://host:8786) to use instead of "
        "a local cluster; --workers is then ignored.",
        show_default=False,
    ),
]

#: ``--f0-hz`` and ``--z0-kg-s``, shared by the commands that read a recorded-run session.
F0Option = Annotated[
    Optional[float],  # noqa: UP045
    typer.Option(
        "--f0-hz",
        help="Nominal open-string fundamental of a session, Hz (needed without f0_hz in "
        "instrument.toml; wins over it, with a note).",
        show_default=False,
    ),
]
Z0Option = Annotated[
    Optional[float],  # noqa: UP045
    typer.Option(
        "--z0-kg-s",
        help="String impedance Z0 of a session, kg/s (needed without z0_kg_s in "
        "instrument.toml; wins over it, with a note).",
        show_default=False,
    ),
]

#: Set by the global ``--traceback`` flag.
STATE = {"traceback": False, "quiet": False}


@contextlib.contextmanager
def notes_on_stderr() -> Iterator[None]:
    """Print each :class:`~playmap.errors.PlaymapNote` warning as one ``playmap: ...`` line
    on stderr (every time); other warnings are shown as before."""
    with warnings.catch_warnings():
        warnings.simplefilter("always", PlaymapNote)
        show_other = warnings.showwarning

        def show(message: Any, category: type[Warning], *args: Any, **kwargs: Any) -> None:
            if issubclass(category, PlaymapNote):
                print(f"playmap: {message}", file=sys.stderr, flush=True)
            else:
                show_other(message, category, *args, **kwargs)

        warnings.showwarning = show
        yield


def handle_errors(fn: F) -> F:
    """Map exceptions to exit codes: InputError -> 2, other errors -> 1; one line on stderr."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        from playmap.executor import interrupt_guard

        try:
            with interrupt_guard(), notes_on_stderr():
                return fn(*args, **kwargs)
        except typer.Exit:
            raise
        except InputError as exc:
            _traceback_if_asked()
            print(f"playmap: error: {exc}", file=sys.stderr)
            raise typer.Exit(2) from None
        except OSError as exc:
            _traceback_if_asked()
            # disk full, unwritable or vanished paths: say which file and why, in one line
            where = exc.filename or "output"
            print(f"playmap: error: cannot use {where}: {exc.strerror or exc}", file=sys.stderr)
            raise typer.Exit(1) from None
        except KeyboardInterrupt as exc:
            from playmap.executor import Terminated

            if isinstance(exc, Terminated):  # 128 + SIGTERM, as the shell reports a kill
                print("playmap: terminated (SIGTERM)", file=sys.stderr)
                raise typer.Exit(143) from None
            print("playmap: interrupted", file=sys.stderr)
            raise typer.Exit(130) from None
        except Exception as exc:
            _traceback_if_asked()
            print(f"playmap: error: {type(exc).__name__}: {exc}", file=sys.stderr)
            raise typer.Exit(1) from None

    return wrapper  # type: ignore[return-value]


def _traceback_if_asked() -> None:
    """With ``--traceback``, print the exception being handled; the exit code stays the
    same (2 for bad input), so a script's handling does not change with the flag."""
    if STATE["traceback"]:
        import traceback

        traceback.print_exc()


def progress_enabled(quiet: bool) -> bool:
    """Progress bars only on a terminal, and not with ``--quiet``."""
    return not (quiet or STATE["quiet"]) and sys.stderr.isatty()
