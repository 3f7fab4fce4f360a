"""Print the mutation score of the modules mutmut has run (``make mutate``; docs/testing.md).

Reads mutmut's result files (``mutants/src/**/*.py.meta``) and prints, per module,
killed / survived / timeout / no tests and the score killed / (all checked), a
timeout counting as killed (the mutant made the tests hang). With ``--survivors``
the surviving mutants are listed too (``mutmut show NAME`` prints one's diff).
Standard library only.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

KILLED = {1, 3, 36, -24, 24, 152, 255, 37}  # test failure, pytest error, timeouts, type check
SURVIVED = {0}
NO_TESTS = {5, 33}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("modules", nargs="*", help="dotted names, e.g. stratagem.bounds, or a package "
                    "(stratagem.domains.dpomdp: each of its modules) (default: all run)")
    ap.add_argument("--mutants", default="mutants", help="mutmut's mutants directory")
    ap.add_argument("--survivors", action="store_true", help="list the surviving mutants")
    args = ap.parse_args(argv)
    root = Path(args.mutants) / "src"
    metas = sorted(root.rglob("*.py.meta"))
    if not metas:
        print(f"no mutmut results under {root}: run `make mutate` first", file=sys.stderr)
        return 1
    print(f"{'module':32} {'killed':>7} {'survived':>8} {'timeout':>7} {'no tests':>8} "
          f"{'unchecked':>9} {'score':>6}")
    for meta in metas:
        module = ".".join(meta.relative_to(root).with_suffix("").with_suffix("").parts)
        if args.modules and not any(module == m or module.startswith(m + ".")
                                    for m in args.modules):  # a package: its modules
            continue
        codes = json.loads(meta.read_text())["exit_code_by_key"]
        count = Counter()
        survivors = []
        for name, code in codes.items():
            if code is None:
                count["unchecked"] += 1
            elif code in SURVIVED:
                count["survived"] += 1
                survivors.append(name)
            elif code in NO_TESTS:
                count["no tests"] += 1
            elif code in KILLED:
                count["timeout" if code not in (1, 3, 37) else "killed"] += 1
            else:
                count["other"] += 1
        checked = count["killed"] + count["timeout"] + count["survived"] + count["no tests"]
        if not checked:
            continue
        score = (count["killed"] + count["timeout"]) / checked
        print(f"{module:32} {count['killed']:7} {count['survived']:8} {count['timeout']:7} "
              f"{count['no tests']:8} {count['unchecked']:9} {score:6.1%}")
        if args.survivors:
            for name in sorted(survivors, key=_natural):
                print(f"    survived: {name}")
    return 0


def _natural(name: str):
    head, _, n = name.rpartition("_")
    return (head, int(n) if n.isdigit() else 0)


if __name__ == "__main__":
    sys.exit(main())
