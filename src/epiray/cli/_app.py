"""The root typer application and the error handling shared by every command."""

from __future__ import annotations

import sys

import typer
from rich.console import Console

app = typer.Typer(
    name="epiray",
    help="Multiple-view geometry and automated inspection for industrial radioscopy.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console(stderr=True, soft_wrap=True)

# Errors that describe bad input: printed as one clear line, never as a traceback.
USER_ERRORS: tuple[type[BaseException], ...] = (ValueError, OSError, KeyError)


def main() -> None:
    """Entry point of the console script."""
    from . import commands  # noqa: F401  (registers the commands on app)

    try:
        app(standalone_mode=False)
    except typer.Exit as done:
        sys.exit(done.exit_code)
    except (typer.Abort, KeyboardInterrupt):
        console.print("[red]aborted[/red]")
        sys.exit(130)
    except USER_ERRORS as error:
        console.print(f"[red]error:[/red] {error}", highlight=False)
        sys.exit(2)
    except Exception as error:
        # Usage errors (bad option values) know how to show themselves and their exit code.
        show = getattr(error, "show", None)
        if callable(show) and isinstance(getattr(error, "exit_code", None), int):
            show()
            sys.exit(error.exit_code)
        raise
