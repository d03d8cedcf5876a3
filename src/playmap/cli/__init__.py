"""The ``playmap`` command line (typer). Each command lives in its own module and imports the
library lazily inside its body, so ``playmap --help`` stays fast."""

from __future__ import annotations

import typer

from playmap.cli import _common

app = typer.Typer(
    no_args_is_help=True,
    add_completion=False,
    help="Playability maps of bowed strings: simulate, sweep, classify, plot, diagnose.",
)


@app.callback()
def main(
    traceback: bool = typer.Option(False, "--traceback", help="Show Python tracebacks on error."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars."),
) -> None:
    """Playability maps of bowed strings."""
    _common.STATE["traceback"] = traceback
    _common.STATE["quiet"] = quiet


def _register() -> None:
    import importlib

    for module in ("simulate", "sweep", "classify", "plot", "import_runs", "diagnose"):
        try:
            importlib.import_module(f"playmap.cli.{module}").register(app)
        except ModuleNotFoundError as exc:
            if exc.name != f"playmap.cli.{module}":
                raise


_register()


def run() -> None:
    """The ``playmap`` entry point: :data:`app`, with the parser's usage errors (a bad option
    or argument) as one line on stderr and exit code 2, like every other bad input."""
    import sys

    try:
        code = app(standalone_mode=False)
    except typer.Abort:  # Ctrl-C while the parser itself was reading input
        print("playmap: interrupted", file=sys.stderr)
        sys.exit(130)
    except Exception as exc:
        # click's ClickException family (typer may vendor its own click): a message and a code
        message, exit_code = getattr(exc, "format_message", None), getattr(exc, "exit_code", None)
        if message is None or not isinstance(exit_code, int):
            raise
        ctx = getattr(exc, "ctx", None)
        where = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
        if message():  # empty after a bare command, whose help was printed instead
            print(f"playmap: error: {message()}{where}", file=sys.stderr)
        sys.exit(exit_code)
    sys.exit(code if isinstance(code, int) else 0)
