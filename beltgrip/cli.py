"""`beltgrip VERB ...`: one entry point, one module per verb under beltgrip/commands/.

A verb module has a docstring (its first line is the verb's one-line help),
`add_arguments(parser)` and `main(args) -> int`. Modules are imported only when their
verb runs, so `beltgrip --help` is quick and a verb's heavy imports (MuJoCo, the
RealSense SDK) cost nothing elsewhere.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import sys
from pathlib import Path

COMMANDS_DIR = Path(__file__).resolve().parent / "commands"

# The order `beltgrip --help` lists verbs in: the main job first, then the rest.
ORDER = [
    "demo",
    "eval",
    "sweep",
    "launch",
    "node",
    "record",
    "info",
    "replay",
    "regress",
    "recover",
    "compress",
    "export",
    "emulator",
    "setup-motors",
    "calibrate",
    "doctor",
    "bench",
]


def verb_of(module: str) -> str:
    """A verb's name from its module's: `setup_motors.py` is `beltgrip setup-motors`."""
    return module.replace("_", "-")


def _verbs() -> dict[str, str]:
    """{verb: one-line help} for every module in beltgrip/commands, read without importing."""
    found = {}
    for path in COMMANDS_DIR.glob("*.py"):
        if path.stem.startswith("_"):
            continue
        doc = ast.get_docstring(ast.parse(path.read_text())) or ""
        found[verb_of(path.stem)] = doc.strip().splitlines()[0] if doc.strip() else ""
    rank = {v: i for i, v in enumerate(ORDER)}
    return dict(sorted(found.items(), key=lambda kv: (rank.get(kv[0], 99), kv[0])))


def build_parser(verbs: dict[str, str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="beltgrip",
        description="In-hand rotation with a belt gripper: pipelines, simulator, tools.",
    )
    sub = parser.add_subparsers(dest="verb", metavar="VERB")
    for verb, help_line in verbs.items():
        sub.add_parser(verb, help=help_line, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    verbs = _verbs()
    top = build_parser(verbs)
    if not argv or argv[0] in ("-h", "--help"):
        top.print_help()
        return 0 if argv else 2
    verb = argv[0]
    if verb not in verbs:
        top.print_usage(sys.stderr)
        print(f"beltgrip: unknown verb {verb!r}; see beltgrip --help", file=sys.stderr)
        return 2
    module = importlib.import_module(f"beltgrip.commands.{verb.replace('-', '_')}")
    parser = argparse.ArgumentParser(
        prog=f"beltgrip {verb}",
        description=module.__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    module.add_arguments(parser)
    args = parser.parse_args(argv[1:])
    try:
        return int(module.main(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
