"""Run every ``benchmarks/bench_*.py`` script in turn, each in its own process.

    .venv/bin/python benchmarks/run_all.py               # all of them
    .venv/bin/python benchmarks/run_all.py engine ctf    # bench_engine.py, bench_ctf.py

Each script's output is printed as it runs, under a header; the exit code is
1 if any script failed (or timed out), else 0.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
TIMEOUT_S = 600  # per script


def scripts(names: list[str]) -> list[Path]:
    """The benchmark scripts, all or those named (``engine`` or ``bench_engine.py``)."""
    found = sorted(HERE.glob("bench_*.py"))
    if not names:
        return found
    wanted = {n.removeprefix("bench_").removesuffix(".py") for n in names}
    chosen = [p for p in found if p.stem.removeprefix("bench_") in wanted]
    unknown = wanted - {p.stem.removeprefix("bench_") for p in chosen}
    if unknown:
        known = ", ".join(p.stem.removeprefix("bench_") for p in found)
        raise SystemExit(f"no benchmark named {', '.join(sorted(unknown))} (have: {known})")
    return chosen


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Run the benchmark scripts.")
    parser.add_argument("names", nargs="*", help="benchmarks to run (default: all)")
    parser.add_argument("--timeout", type=float, default=TIMEOUT_S, help="seconds per script")
    args = parser.parse_args(argv)
    results = []
    for path in scripts(args.names):
        print(f"=== {path.name} ===", flush=True)
        t0 = time.perf_counter()
        try:
            rc = subprocess.run([sys.executable, str(path)], cwd=HERE.parent,
                                timeout=args.timeout).returncode
        except subprocess.TimeoutExpired:
            rc = "timeout"
        results.append((path.name, rc, time.perf_counter() - t0))
        print(flush=True)
    print("=== summary ===")
    for name, rc, seconds in results:
        print(f"{name:32s} {'ok' if rc == 0 else f'FAILED ({rc})':14s} {seconds:7.1f} s")
    return 0 if all(rc == 0 for _, rc, _ in results) else 1


if __name__ == "__main__":
    sys.exit(main())
