"""`prior bench viewer` end to end, briefly: the real processes (router, sim server, viewer, the
browser stand-in), 2-second phases, one round. It prints one JSON object on stdout whose ratios
are the ones of its printed rates."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # real processes (and a browser): `-m "not slow"` skips them

pytestmark = pytest.mark.timeout(120)

REPO = Path(__file__).resolve().parents[2]
PHASES = ("none", "idle", "watched")


def run_bench(*extra: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "prior_cli", "bench", "viewer", "--envs", "4", "--seconds", "2", "--repeats", "1",
           "--preset", "cpu-small", *extra]
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=110)


def test_prior_bench_viewer_prints_one_json_object():
    done = run_bench()
    assert done.returncode == 0, done.stderr[-3000:]
    lines = done.stdout.strip().splitlines()
    assert len(lines) == 1, done.stdout  # the JSON object only; progress went to stderr
    result = json.loads(lines[0])
    assert "[bench] 0: no viewer" in done.stderr and "[bench] 0: watched viewer" in done.stderr
    assert {"envs", "seconds_per_phase", "repeats", "preset", "max_fps", "steps_per_s", "mean",
            "viewer_cpu_idle", "viewer_cpu_watched", "ws_kbytes_per_s"} <= set(result)
    assert (result["envs"], result["seconds_per_phase"], result["repeats"]) == (4, 2.0, 1)
    rates, mean = result["steps_per_s"], result["mean"]
    for phase in PHASES:
        assert len(rates[phase]) == 1 and rates[phase][0] > 0, rates
        assert mean[phase] == pytest.approx(float(np.mean(rates[phase])))
    assert mean["watched_over_none"] == pytest.approx(mean["watched"] / mean["none"])
    assert mean["idle_over_none"] == pytest.approx(mean["idle"] / mean["none"])
    # the browser stand-in received the viewer's scene while it watched
    assert result["ws_kbytes_per_s"] is not None and result["ws_kbytes_per_s"] > 0
