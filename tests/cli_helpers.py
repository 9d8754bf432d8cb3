"""Running the ``epiray`` command line inside the test process."""

from __future__ import annotations

import sys

import pytest


def run_cli(args: list[str], capsys) -> tuple[int, str, str]:
    """Run ``epiray ARGS`` through the real entry point; return (exit code, stdout, stderr)."""
    from epiray.cli import main

    old = sys.argv
    sys.argv = ["epiray", *map(str, args)]
    try:
        with pytest.raises(SystemExit) as done:
            main()
            sys.exit(0)
    finally:
        sys.argv = old
    out = capsys.readouterr()
    code = done.value.code
    return (0 if code is None else int(code)), out.out, out.err
