"""What the process-level fault tests read from a learner's output."""

from __future__ import annotations

import re
import time

from tests.faults.procs import Proc

ITERATION = re.compile(r"\[learner\] it\s+(\d+)/")


def iterations(proc: Proc) -> list[int]:
    """The iterations the learner reported so far, in order."""
    return [int(x) for x in ITERATION.findall(proc.output())]


def last_iteration(proc: Proc) -> int:
    done = iterations(proc)
    return done[-1] if done else 0


def wait_iterations(proc: Proc, count: int, timeout_s: float = 60.0, after: int | None = None) -> float:
    """Wait until the learner reported `count` more iterations than `after` (default: now); returns the
    monotonic time it did. Fails if the learner exits first."""
    base = len(iterations(proc)) if after is None else after
    deadline = time.monotonic() + timeout_s
    while len(iterations(proc)) < base + count:
        if not proc.alive():
            raise AssertionError(f"the learner exited ({proc.exitcode}):\n{proc.output()[-5000:]}")
        if time.monotonic() > deadline:
            raise AssertionError(f"the learner did not report {count} more iterations within {timeout_s} s:\n"
                                 f"{proc.output()[-5000:]}")
        time.sleep(0.05)
    return time.monotonic()


def tracebacks(proc: Proc) -> list[str]:
    out = proc.output()
    return [out[i:i + 2000] for i in (m.start() for m in re.finditer("Traceback", out))]
