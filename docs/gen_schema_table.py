"""The "Keys" table of ``scenes/README.md``, generated from the scenario schema.

The table lists every YAML key of the planner's scenario file (:class:`planner.worlds.PlanScenario`:
the world's sections of ``scenes`` and the planner's), from the fields' metadata
(:func:`scenes.schema.schema_table`). It lies between the two marker lines below in the README;
``tests/scenes/test_scenes_scenario.py`` checks that it is up to date.

    python docs/gen_schema_table.py          # rewrite the table in scenes/README.md
    python docs/gen_schema_table.py --check  # exit 1 when it is out of date
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "scenes" / "README.md"
BEGIN = "<!-- generated: scenario keys (docs/gen_schema_table.py) -->"
END = "<!-- end generated: scenario keys -->"


def table():
    """The markdown table of every scenario key."""
    from planner.worlds import PlanScenario
    from scenes.schema import schema_table

    return schema_table(PlanScenario)


def render(text):
    """``text`` (the README) with the table between the markers replaced by the generated one."""
    head, rest = text.split(BEGIN + "\n", 1)
    _, tail = rest.split(END, 1)
    return head + BEGIN + "\n" + table() + END + tail


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    text = README.read_text(encoding="utf-8")
    new = render(text)
    if "--check" in argv:
        return 0 if new == text else 1
    README.write_text(new, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    raise SystemExit(main())
