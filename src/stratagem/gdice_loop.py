"""The G-DICE run loop: progress, metrics, checkpoints and Ctrl-C (``run_gdice``).

``run_gdice`` drives ``gdice.ask`` / ``gdice.tell`` with any scorer. It appends
one JSON line per iteration to ``metrics.jsonl``, checkpoints (atomically, see
``stratagem.checkpoint``) once ``checkpoint_seconds`` of wall time have passed
since the last one (10 s by default), every ``checkpoint_every`` iterations if
that is given, and always at the end; on Ctrl-C (SIGINT) it finishes the
current iteration, checkpoints and raises ``Interrupted`` (an iteration still running
``STOP_GRACE_S`` after the Ctrl-C is dropped instead, and the checkpoint holds the
iterations before it: either way the run resumes to the uninterrupted result). Metric lines are
buffered and written just before each checkpoint (and at any exit), so the
metrics file never runs behind the checkpoint: lines past it, left by a crash,
are dropped on resume. Writing both every iteration cost about 4 ms, 40% of a
small iteration. Because sampling and simulation streams are indexed by (seed,
iteration), a resumed run gives the same result as an uninterrupted one.

``stratagem.training.train`` runs it (and re-exports ``run_gdice``,
``Interrupted`` and ``load_checkpoint``); it is the loop alone, free of domains
and scorers, as evosax keeps its loop apart from ``ask`` / ``tell``.
"""

from __future__ import annotations

import json
import signal
import threading
import time
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from stratagem import gdice
from stratagem.checkpoint import CHECKPOINT_SECONDS, load_state, save_state
from stratagem.engine.domain import Domain
from stratagem.engine.simulate import interrupt_check
from stratagem.errors import StratagemError, UserEnvironmentError


class Interrupted(StratagemError):
    """The run was stopped by Ctrl-C after a checkpoint; it can be resumed."""


STOP_GRACE_S = 0.25  # a Ctrl-C lets the iteration finish (and checkpoint) for this long:
# a short iteration ends in its grace and nothing is lost; a long one is abandoned so
# that the command exits within about a second (benchmarks/bench_ctrl_c.py)


@contextmanager
def _sigint_flag():
    """Turn the first Ctrl-C into a flag checked between iterations.

    An iteration still running ``STOP_GRACE_S`` after the Ctrl-C (a long one) is
    abandoned between two simulation chunks (``KeyboardInterrupt``): the run
    then resumes from the previous iteration's checkpoint.
    """
    flag = {"stop": False, "when": 0.0, "abandoned": False}
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handler(signum, frame):
        if flag["stop"]:  # a second Ctrl-C stops at once
            raise KeyboardInterrupt
        flag["stop"] = True
        flag["when"] = time.monotonic()

    def between_chunks():
        if flag["stop"] and time.monotonic() - flag["when"] > STOP_GRACE_S:
            flag["abandoned"] = True
            raise KeyboardInterrupt

    old = signal.signal(signal.SIGINT, handler)
    try:
        with interrupt_check(between_chunks):
            yield flag
    finally:
        signal.signal(signal.SIGINT, old)


def run_gdice(
    scorer: gdice.Scorer,
    state: gdice.GDiceState,
    config: gdice.GDiceConfig,
    *,
    run_dir: Path | None = None,
    checkpoint_every: int | None = None,
    checkpoint_seconds: float | None = CHECKPOINT_SECONDS,
    progress: bool = True,
    label: str = "G-DICE",
    extra: dict | None = None,
    on_iteration: Callable[[gdice.GDiceState], None] | None = None,
    reader: gdice.Reader | None = None,
) -> gdice.GDiceState:
    """Iterate until ``config.iterations`` are done; returns the final state.

    A checkpoint is written when ``checkpoint_seconds`` have passed since the last
    one, or the iteration count is a multiple of ``checkpoint_every``, whichever
    comes first (``None`` turns either rule off), and always at the end or on Ctrl-C.
    """
    _check_checkpoint_policy(checkpoint_every, checkpoint_seconds)
    metrics = None
    pending: list[str] = []  # metric lines not yet written
    if run_dir is not None:
        run_dir = Path(run_dir)
        try:
            metrics = open(run_dir / "metrics.jsonl", "a")
            _truncate_metrics(run_dir / "metrics.jsonl", state.iteration)
        except OSError as exc:
            raise UserEnvironmentError(run_dir / "metrics.jsonl", exc.strerror or str(exc)) from None
    bar = _Progress(label, config.iterations, state.iteration, enabled=progress)
    last_save = time.monotonic()
    saved = state.iteration  # the iteration of the last checkpoint on disk
    flag = {"abandoned": False}
    try:
        with _sigint_flag() as flag, bar:
            while state.iteration < config.iterations:
                t0 = time.perf_counter()
                batch = gdice.ask(state, config)
                values = scorer(batch, state.iteration)
                state, row = gdice.tell(state, config, batch, values,
                                        seconds=time.perf_counter() - t0, reader=reader)
                state.history = [*state.history, row]  # the run loop keeps the history
                if metrics is not None:
                    pending.append(json.dumps(row) + "\n")
                bar.update(row)
                if on_iteration is not None:
                    on_iteration(state)
                last = state.iteration >= config.iterations
                stop = flag["stop"]  # read once: a Ctrl-C from here on waits for the next round
                due = ((checkpoint_every is not None and state.iteration % checkpoint_every == 0)
                       or (checkpoint_seconds is not None
                           and time.monotonic() - last_save >= checkpoint_seconds))
                if run_dir is not None and (last or stop or due):
                    _write_lines(metrics, pending)  # metrics first: never behind the checkpoint
                    save_state(run_dir, state, extra)
                    last_save, saved = time.monotonic(), state.iteration
                if stop and not last:
                    where = f" --resume {run_dir}" if run_dir is not None else ""
                    raise Interrupted(
                        f"interrupted after iteration {state.iteration}/{config.iterations}; "
                        f"checkpoint saved. Continue with the same command and{where}"
                        if run_dir is not None else
                        f"interrupted after iteration {state.iteration}/{config.iterations}"
                    )
    except BaseException as exc:
        # A simulator that raised (a Python domain, a lost cluster) or Ctrl-C inside a long
        # iteration (raised between two simulation chunks, inside the scorer, so the state
        # is that of the last completed iteration): keep the iterations done so far, so that
        # the run resumes from the last completed one. A second Ctrl-C may land anywhere
        # (between tell and the history, say): nothing is saved then.
        dropped = isinstance(exc, KeyboardInterrupt) and flag["abandoned"]
        if run_dir is not None and state.iteration > saved and (
                dropped or isinstance(exc, Exception)):
            _write_lines(metrics, pending)
            save_state(run_dir, state, extra)
        if dropped and state.iteration > 0:
            where = (f"; checkpoint saved. Continue with the same command and --resume {run_dir}"
                     if run_dir is not None else "")
            raise Interrupted(
                f"interrupted during iteration {state.iteration + 1}/{config.iterations}, "
                f"which was dropped (still running {STOP_GRACE_S:g} s after the Ctrl-C); "
                f"{state.iteration} iterations done{where}") from None
        raise
    finally:
        if metrics is not None:
            _write_lines(metrics, pending)  # lines past the checkpoint go on a resume
            metrics.close()
    return state


def _check_checkpoint_policy(every: int | None, seconds: float | None) -> None:
    """Refuse a checkpoint interval that is not a positive count or a non-negative time."""
    if every is not None and (isinstance(every, bool) or not isinstance(every, int | np.integer)
                              or every < 1):
        raise StratagemError(f"checkpoint_every must be a positive integer or None, got {every!r}")
    if seconds is not None and (isinstance(seconds, bool)
                                or not isinstance(seconds, int | float | np.integer | np.floating)
                                or not seconds >= 0 or seconds == float("inf")):
        raise StratagemError(
            f"checkpoint_seconds must be a finite number of seconds >= 0 or None, got {seconds!r}")


def _write_lines(f, pending: list[str]) -> None:
    """Append the buffered metric lines to ``f`` in one write and flush it."""
    if pending:
        try:
            f.write("".join(pending))
            f.flush()
        except OSError as exc:  # a full disk: the environment, not a bug
            raise UserEnvironmentError(Path(f.name), exc.strerror or str(exc)) from None
        pending.clear()


def _truncate_metrics(path: Path, iteration: int) -> None:
    """Drop metric lines past the checkpoint's iteration (written after it, before a crash)."""
    if not path.exists():
        return
    keep = []
    for line in path.read_text().splitlines():
        try:
            if json.loads(line).get("iteration", 0) <= iteration:
                keep.append(line)
        except ValueError:
            continue  # a torn last line
    path.write_text("".join(x + "\n" for x in keep))


def load_checkpoint(run_dir: Path, domain: Domain, config: gdice.GDiceConfig) -> gdice.GDiceState:
    """The state checkpointed in ``run_dir``, checked whole and to fit ``domain`` and ``config``."""
    state, _ = load_state(run_dir)
    _check_checkpoint_fits(state, domain, config, run_dir)
    return state


def _check_checkpoint_fits(state: gdice.GDiceState, domain: Domain, config: gdice.GDiceConfig,
                           run_dir: Path) -> None:
    """Refuse a checkpoint whose tables do not fit the domain and the settings of the run."""
    k, q, n_act = state.dist.p_action.shape
    n_obs = state.dist.p_next.shape[2]
    want = (domain.n_agents, config.n_nodes, domain.n_actions, domain.n_obs)
    if (k, q, n_act, n_obs) != want:
        raise StratagemError(
            f"{run_dir}: the checkpoint holds controllers for {k} agents, {q} nodes, {n_act} "
            f"macro-actions and {n_obs} observations; this run needs {want[0]}, {want[1]}, "
            f"{want[2]} and {want[3]} (is it another run's checkpoint?)")


LONG_RUN_S = 600.0  # a run estimated longer than this says so once, with how to shorten it


class _Progress:
    """A rich progress bar on stderr: iteration, best, elite mean, seconds per iteration and
    the time left; silent when disabled. After the first iteration, a run whose estimate
    exceeds ``LONG_RUN_S`` prints one line saying so and what makes it shorter."""

    def __init__(self, label: str, total: int, done: int, enabled: bool):
        self.enabled = enabled
        self.label, self.total, self.done = label, total, done
        self._progress = None
        self._t0 = self._warned = None
        self._start = done

    def __enter__(self):
        if self.enabled:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

            self._progress = Progress(
                TextColumn("{task.description}"), BarColumn(bar_width=12), MofNCompleteColumn(),
                TextColumn("{task.fields[info]}"), transient=False, console=Console(stderr=True),
            )
            self._progress.__enter__()
            self._task = self._progress.add_task(self.label, total=self.total,
                                                 completed=self.done, info="")
            self._t0 = time.perf_counter()
        return self

    def update(self, row: dict) -> None:
        if self._progress is None:
            return
        done = row["iteration"] - self._start  # iterations of this process (a resume: since it)
        per = (time.perf_counter() - self._t0) / max(done, 1)
        left = per * (self.total - row["iteration"])
        info = (f"best {row['best_ever']:.2f}  elite mean {row['elite_mean']:.2f}  "
                f"{per:.2f} s/it  ETA {_clock(left)}")
        self._progress.update(self._task, completed=row["iteration"], info=info)
        if self._warned is None:
            self._warned = left > LONG_RUN_S
            if self._warned:
                self._progress.console.print(
                    f"note: about {_clock(left)} to go at {per:.1f} s per iteration; fewer "
                    f"--iterations, --samples or --episodes (or --threads / --backend, "
                    f"--workers) make it shorter, and Ctrl-C then --resume continues it later")

    def __exit__(self, *exc):
        if self._progress is not None:
            self._progress.__exit__(*exc)
        return False


def _clock(seconds: float) -> str:
    """``1:05:09``, ``4:07`` (hours only when there are some)."""
    s = int(round(max(seconds, 0.0)))
    h, rest = divmod(s, 3600)
    m, sec = divmod(rest, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m}:{sec:02d}"
