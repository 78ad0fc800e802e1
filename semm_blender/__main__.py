"""`python -m semm_blender ...`: register the add-on in this process, then run the command line (`cli`)."""

import sys

from . import register
from .cli import run


def main(argv: list[str] | None = None) -> int:
    """Register the add-on in this process, then run `argv` (default: the process's arguments)."""
    register()
    return run(sys.argv[1:] if argv is None else argv)


if __name__ == "__main__":
    raise SystemExit(main())
