"""``python -m planner``: see :mod:`planner.cli`."""

import sys


def _run():
    """:func:`planner.cli.main`, with Ctrl-C during the imports (seconds: numba, OMPL) as one
    line ``interrupted`` and exit status 130 too, never a traceback."""
    try:
        from planner.cli import main

        return main()
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        return 130


if __name__ == "__main__":
    sys.exit(_run())
