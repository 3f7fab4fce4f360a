"""How fast Ctrl-C stops a run of a Python simulator: the time from SIGINT to exit, 10 tries each.

    .venv/bin/python benchmarks/bench_ctrl_c.py             # 10 tries of each case
    .venv/bin/python benchmarks/bench_ctrl_c.py --tries 3 --cases pool

Cases, each a real ``stratagem train`` process interrupted inside its first G-DICE
iteration (which would take far longer than the wait):

- ``single``: a Python simulator whose step sleeps 10 ms, run in this process;
- ``pool``: the same simulator on ``--backend pool --workers 2``;
- ``mpe``: the MPE example (``examples/mpe_tag.py:tag_domain``, mpe2's simple_tag) at the
  command's default budgets (an iteration there takes about a minute).

Each try waits until the run directory holds its ``config.toml`` (the run has started), then
a random 0.5-2.0 s more, so the signal lands at different points of the iteration; it then
sends SIGINT and times the exit. Every try must exit 130 without a traceback. Printed per
case: min, median, p90 and max seconds, and how many tries took over 1 s (the target: none).
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_engine import machine  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TARGET_S = 1.0

SLOW_SIM = textwrap.dedent('''
    import time
    from stratagem.domains.python import python_domain

    class Slow:
        def reset(self, seed):
            self.t = 0
        def step(self, actions):
            time.sleep(0.01)
            self.t += 1
            return {"a": 0, "b": 0}, 1.0, False

    def make():
        return python_domain("slow", Slow, ("a", "b"), (("x", "y"), ("x", "y")),
                             (("o",), ("o",)), horizon=10)
''')

SLOW_ARGS = ["--domain", "slow_sim.py:make", "--nodes", "2", "--iterations", "3",
             "--samples", "20", "--elites", "2", "--episodes", "20", "--final-episodes", "10",
             "--no-polish", "--no-compare"]
CASES = {
    "single": SLOW_ARGS,
    "pool": [*SLOW_ARGS, "--backend", "pool", "--workers", "2"],
    "mpe": ["--domain", f"{ROOT / 'examples' / 'mpe_tag.py'}:tag_domain",
            "--domain-arg", "tactic=flee"],
}


def one_try(args: list[str], folder: Path, rng: random.Random) -> tuple[float, int, str]:
    """Start one run, interrupt it inside its first iteration; (seconds to exit, rc, stderr)."""
    out = folder / f"run{rng.randrange(10**9)}"
    argv = [sys.executable, "-m", "stratagem", "train", *args, "--out", str(out), "--quiet"]
    p = subprocess.Popen(argv, cwd=folder, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                         text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        deadline = time.monotonic() + 120
        while not (out / "config.toml").exists():
            if p.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"the run did not start: {p.communicate()[1][-2000:]}")
            time.sleep(0.05)
        time.sleep(rng.uniform(0.5, 2.0))
        if p.poll() is not None:
            raise SystemExit(f"the run ended before the signal: {p.communicate()[1][-2000:]}")
        sent = time.monotonic()
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=120)
        return time.monotonic() - sent, p.returncode, err
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tries", type=int, default=10, help="tries per case (default 10)")
    parser.add_argument("--cases", nargs="+", choices=sorted(CASES), default=list(CASES))
    args = parser.parse_args(argv)
    print(machine())
    cases = list(args.cases)
    try:
        import mpe2  # noqa: F401
    except ImportError:
        if "mpe" in cases:
            print("mpe skipped: mpe2 is not installed (pip install 'stratagem[mpe]')")
            cases.remove("mpe")
    rng = random.Random(0)
    failed = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "slow_sim.py").write_text(SLOW_SIM)
        print(f"\n{'case':<8} {'tries':>5} {'min':>6} {'median':>7} {'p90':>6} {'max':>6}"
              f"  over {TARGET_S:g} s")
        for case in cases:
            took = []
            for _ in range(args.tries):
                seconds, rc, err = one_try(CASES[case], folder, rng)
                if rc != 130 or "Traceback" in err:
                    failed.append(f"{case}: exit {rc}: {err.strip()[-300:]}")
                took.append(seconds)
            took.sort()
            p90 = took[min(len(took) - 1, int(0.9 * len(took)))]
            over = sum(t > TARGET_S for t in took)
            print(f"{case:<8} {len(took):>5} {took[0]:>6.2f} {statistics.median(took):>7.2f} "
                  f"{p90:>6.2f} {took[-1]:>6.2f}  {over}", flush=True)
    for line in failed:
        print("FAILED " + line)
    print(f"load at the end {os.getloadavg()[0]:.2f}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
