"""SIGKILL the learner while it writes checkpoints, then `--resume`: it goes on from the last complete
checkpoint, and no partial file ever replaces a good one.

atomic_save writes a temp file in the same folder, fsyncs it, renames it over the target (os.replace) and
fsyncs the folder; a writer killed before the rename leaves only its temp file, which the next save
removes. The process test runs `prior train` (the learner's runner and checkpoints, with its envs in the
same process; save_interval 1, tiny envs: tests/faults/fault-tiny.yaml) and kills it again and again: half
the kills the moment a temp file appears (mid-write), half at a random time. After every kill each
checkpoint on disk loads, latest.pt is the newest (or, killed between the two files of one save, the one
before), and the next `--resume` starts exactly at latest.pt's iteration."""

from __future__ import annotations

import os
import random
import signal
import time
from pathlib import Path

import pytest
import torch

from services.learner.serving import checkpoint as ck
from services.learner.serving.checkpoint import LATEST, atomic_save, load_checkpoint
from tests.faults.procs import TINY

KILLS = 4  # the slow variant: 20
SLOW_KILLS = 20


def fake_checkpoint(iteration: int) -> dict:
    return {"format": ck.CHECKPOINT_FORMAT, "iteration": iteration, "actor_state_dict": {"w": torch.ones(3)},
            "learner_config": "{}", "obs_dims": "{}"}


# ---- atomic_save alone -----------------------------------------------------------------------------

def test_atomic_save_writes_fsyncs_then_renames_then_fsyncs_the_folder(tmp_path, monkeypatch):
    calls = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(ck.os, "fsync", lambda fd: (calls.append(("fsync", Path(os.readlink(f"/proc/self/fd/{fd}"))
                                                                   .name)), real_fsync(fd))[1])
    monkeypatch.setattr(ck.os, "replace", lambda a, b: (calls.append(("replace", Path(b).name)), real_replace(a, b))[1])
    target = tmp_path / "ckpt" / LATEST
    atomic_save(fake_checkpoint(1), target)
    assert [c[0] for c in calls] == ["fsync", "replace", "fsync"]
    assert calls[0][1].startswith(f".{LATEST}.") and calls[0][1].endswith(".tmp")  # the temp file's data first
    assert calls[1][1] == LATEST and calls[2][1] == "ckpt"  # then the rename, then the folder
    assert load_checkpoint(target)["iteration"] == 1 and not list(target.parent.glob(".*.tmp"))


def test_a_save_that_fails_half_way_leaves_the_good_file_alone(tmp_path, monkeypatch):
    target = tmp_path / LATEST
    atomic_save(fake_checkpoint(7), target)

    def torn_save(obj, f):
        f.write(b"PK\x03\x04 half a checkpoint")
        raise OSError("disk full")

    monkeypatch.setattr(ck.torch, "save", torn_save)
    with pytest.raises(OSError, match="disk full"):
        atomic_save(fake_checkpoint(8), target)
    assert load_checkpoint(target)["iteration"] == 7 and not list(tmp_path.glob(".*.tmp"))


def test_ctrl_c_during_a_save_waits_for_it_then_interrupts(tmp_path, monkeypatch):
    target = tmp_path / LATEST
    real_save = torch.save

    def interrupted_save(obj, f):
        f.write(b"")  # the temp file is open
        os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C now, half-way through the write
        real_save(obj, f)

    monkeypatch.setattr(ck.torch, "save", interrupted_save)
    with pytest.raises(KeyboardInterrupt):
        atomic_save(fake_checkpoint(3), target)
    assert load_checkpoint(target)["iteration"] == 3 and not list(tmp_path.glob(".*.tmp"))
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_temp_files_of_killed_writers_are_removed_by_the_next_save(tmp_path):
    target = tmp_path / LATEST
    dead = tmp_path / f".{LATEST}.{2 ** 22 + 12345}.tmp"  # above pid_max's default: no such process
    dead.write_bytes(b"torn")
    mine = tmp_path / f".{LATEST}.{os.getpid()}.tmp"  # this pid before (reused): not mid-write now either
    mine.write_bytes(b"torn")
    alive = tmp_path / f".{LATEST}.{os.getppid()}.tmp"  # a live writer: left alone
    alive.write_bytes(b"writing")
    other = tmp_path / f".model_000001.pt.{2 ** 22 + 12345}.tmp"  # another target's: its own save cleans it
    other.write_bytes(b"torn")
    atomic_save(fake_checkpoint(1), target)
    assert not dead.exists() and not mine.exists() and alive.exists() and other.exists()


# ---- a real learner process, killed ------------------------------------------------------------------

def checkpoints(folder: Path) -> dict[str, int]:
    """Every checkpoint file's iteration; fails if any of them does not load."""
    return {p.name: int(load_checkpoint(p)["iteration"]) for p in sorted(folder.glob("*.pt"))}


def kill_during_a_write(proc, folder: Path, timeout_s: float = 60.0) -> bool:
    """SIGKILL `proc` the moment a temp file shows up in `folder`; True if one was still there after the kill
    (the kill landed mid-write)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.alive():
        try:
            names = os.listdir(folder)
        except FileNotFoundError:
            names = []
        if any(n.endswith(".tmp") for n in names):
            proc.signal(9)
            proc.join(10)
            return any(n.endswith(".tmp") for n in os.listdir(folder))
        time.sleep(0.0005)
    raise AssertionError(f"no checkpoint write seen within {timeout_s} s:\n{proc.output()[-3000:]}")


def resumed_at(proc, timeout_s: float = 60.0) -> int:
    """The iteration `prior train --resume` said it resumes from (0 when there was no checkpoint)."""
    end = proc.wait_for("[train] ", timeout_s)
    proc.wait_for("\n", timeout_s, start=end)
    line = proc.output()[end:].splitlines()[0]
    if line.startswith("--resume: no"):
        return 0
    assert line.startswith("resuming from"), line
    return int(line.rsplit(" ", 1)[1])


def kill_loop(launcher, tmp_path: Path, kills: int, seed: int) -> dict:
    rng = random.Random(seed)
    out = tmp_path / "run"
    folder = out / "checkpoints"
    argv = ["train", *TINY, "--out", str(out), "--iterations", "100000", "--resume"]
    mid_write = 0
    history = []
    for k in range(kills):
        before = checkpoints(folder) if folder.exists() else {}
        proc = launcher.start(argv, tmp_path / f"train-{k}.log")
        try:
            start = resumed_at(proc)
            assert start == before.get(LATEST, 0), (start, before)  # the last complete checkpoint
            if k % 2 == 0:
                mid_write += kill_during_a_write(proc, folder)
            else:
                proc.wait_for("[learner] it", 60)  # in training, then anywhere in an iteration or a save
                time.sleep(rng.uniform(0.0, 1.5))
                proc.signal(9)
                proc.join(10)
        finally:
            proc.kill()
        assert proc.exitcode == -9, proc.output()[-3000:]
        after = checkpoints(folder)  # every file there loads: none is torn
        newest = max([v for name, v in after.items() if name != LATEST], default=0)
        latest = after.get(LATEST, 0)  # none yet: killed in the first save
        assert latest in (newest, newest - 1), after  # killed between model_N.pt and latest.pt: N - 1
        assert latest >= before.get(LATEST, 0)
        history.append(latest)
    # a last run to the end: it resumes, cleans the temp files killed writers left, and exits 0
    target = history[-1] + 2
    proc = launcher.start(["train", *TINY, "--out", str(out), "--iterations", str(target), "--resume"],
                          tmp_path / "train-final.log")
    try:
        assert resumed_at(proc) == history[-1]
        assert proc.join(120) == 0, proc.output()[-3000:]
    finally:
        proc.kill()
    final = checkpoints(folder)
    assert final[LATEST] == target
    assert not [p.name for p in folder.iterdir() if p.name.endswith(".tmp")]  # killed writers' temp files: gone
    return {"kills": kills, "mid_write": mid_write, "latest": history}


def test_sigkill_while_checkpointing_then_resume(launcher, tmp_path):
    result = kill_loop(launcher, tmp_path, KILLS, seed=1)
    print(f"\nkills survived: {result['kills']} ({result['mid_write']} mid-write); latest after each: "
          f"{result['latest']}")


@pytest.mark.slow
def test_sigkill_while_checkpointing_then_resume_20_times(launcher, tmp_path):
    result = kill_loop(launcher, tmp_path, SLOW_KILLS, seed=2)
    print(f"\nkills survived: {result['kills']} ({result['mid_write']} mid-write); latest after each: "
          f"{result['latest']}")
    assert result["mid_write"] >= 1  # at least one kill landed between a temp file's creation and its rename
