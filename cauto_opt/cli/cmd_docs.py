"""``cauto-opt docs``: measure the figures the README quotes, and render its generated blocks from them."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cauto_opt.cli.common import emit
from cauto_opt.errors import InputError

DEFAULT_DIR = "docs/measured"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "docs",
        help="measure the README's figures (docs/measured/) and render README.md's generated blocks from them",
        description="Every figure README.md quotes sits in a generated block (<!-- begin generated: NAME --> ... "
        "<!-- end generated -->) rendered from docs/measured/figures.json (cauto-opt docs measure) and "
        "docs/measured/bench.json (cauto-opt bench --json --out docs/measured/bench.json). Run from the "
        "repository root. Example (regenerate everything): cauto-opt docs measure && cauto-opt bench --json --out "
        "docs/measured/bench.json && cauto-opt docs render",
    )
    s = p.add_subparsers(dest="docs_command", required=True)
    m = s.add_parser("measure", help="run the measurements (studies, twin replays, CLI commands) into figures.json",
                     description="Run the measurements the README quotes (studies, twin replays, CLI commands) and "
                     "store each result with its date, commit, machine and load in DIR/figures.json; --only reruns a few "
                     "and keeps the others.",
                     epilog="Example: cauto-opt docs measure --only radius_sweep startup --note 'idle machine'")  # fmt: skip
    m.add_argument("--only", nargs="+", default=None, metavar="NAME", help="run only these measurements (the others are kept)")
    m.add_argument("--dir", default=DEFAULT_DIR, help=f"directory of the measured files (default {DEFAULT_DIR})")
    m.add_argument("--studies", default="studies", help="directory of the study files (default studies)")
    m.add_argument("--note", default=None, help="free text stored with each measurement, e.g. what else ran on the machine")
    m.add_argument("--list", action="store_true", help="list the measurements and exit")
    m.add_argument("--json", action="store_true", help="print machine-readable JSON")
    m.set_defaults(func=measure_cmd)
    r = s.add_parser("render", help="rewrite the generated blocks of the README from the measured files",
                     description="Rewrite every generated block of the README (<!-- begin generated: NAME --> ... "
                     "<!-- end generated -->) from the measured files; --check changes nothing and exits 1 when the "
                     "README differs.",
                     epilog="Example: cauto-opt docs render --check")  # fmt: skip
    r.add_argument("--readme", default="README.md", help="the file to render (default README.md)")
    r.add_argument("--dir", default=DEFAULT_DIR, help=f"directory of the measured files (default {DEFAULT_DIR})")
    r.add_argument("--check", action="store_true", help="change nothing; exit 1 if the README differs from the rendering")
    r.add_argument("--json", action="store_true", help="print machine-readable JSON")
    r.set_defaults(func=render_cmd)


def measure_cmd(args: argparse.Namespace) -> int:
    from cauto_opt.report.measure import MEASUREMENTS, measure

    if args.list:
        emit(args, {name: (fn.__doc__ or "").strip().split("\n\n")[0].replace("\n", " ") for name, fn in MEASUREMENTS.items()})
        return 0
    if args.only:
        unknown = [n for n in args.only if n not in MEASUREMENTS]
        if unknown:
            raise InputError("--only", unknown[0], "one of " + ", ".join(MEASUREMENTS))
    if not (Path(args.studies) / "larmbot_paper.toml").is_file():
        raise InputError("--studies", args.studies, "the directory of the study files (run from the repository root)")
    from cauto_opt.progress import Progress

    path = measure(args.only, args.dir, args.studies, note=args.note, progress=Progress("measure", 0))
    emit(args, {"figures": str(path), "measured": args.only or list(MEASUREMENTS)})
    return 0


def render_cmd(args: argparse.Namespace) -> int:
    from cauto_opt.report.readme import load_measured, readme_problems, render_readme

    readme = Path(args.readme)
    if not readme.is_file():
        raise InputError("--readme", args.readme, "an existing file with generated blocks")
    text = readme.read_text(encoding="utf-8")
    measured = load_measured(args.dir)
    if args.check:
        problems = readme_problems(text, measured)
        emit(args, {"readme": str(readme), "ok": not problems, "problems": problems})
        return 1 if problems else 0
    new = render_readme(text, measured)
    changed = new != text
    if changed:
        readme.write_text(new, encoding="utf-8")
    left = [p for p in readme_problems(new, measured)]
    emit(args, {"readme": str(readme), "changed": changed, "problems": left})
    if left:
        print("cauto-opt docs: " + "; ".join(left), file=sys.stderr)
    return 0
