"""Checkpoints: written atomically (temp file, then os.replace), read with torch.load(weights_only=True).

Reading is for files from anywhere (`prior eval --checkpoint FILE`): load_checkpoint checks the size
(MAX_CHECKPOINT_BYTES, 512 MiB, on disk and unpacked), that the file is torch's zip archive with a
data.pkl, unpickles it with torch's weights-only unpickler (tensors, numbers, strings, containers; no
other global is resolved, so nothing in the file runs) and checks the format and the keys below. Anything
else is a CheckpointError (a ValueError): one line naming the file and what is wrong with it.

Contents (only tensors, numbers and strings, so no arbitrary object is ever unpickled):
    format                 "prior-learner/1"
    iteration              completed PPO iterations; a resumed run continues from here
    actor_state_dict       PriorActor (state estimator inside)
    critic_state_dict      PriorCritic
    optimizer_state_dict   the single Adam of PPO (estimator included)
    learning_rate          current (KL-adaptive) learning rate
    learner_config         LearnerConfig as a JSON string
    config                 the full run config (root PriorConfig) as a JSON string, or "{}"
    obs_dims               ObsDims as a JSON string (network input sizes)
    torch_rng_state        torch CPU RNG state (uint8 tensor)
    averaged_from          (average_checkpoints only) the iterations averaged, e.g. "1600,1625,1650"
"""

from __future__ import annotations

import os
import pickle
import signal
import threading
import zipfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch

from prior_common.config.learner import LearnerConfig

from services.learner.models.actor_critic import PriorActor, build_actor
from services.learner.models.obs_layout import ObsDims

CHECKPOINT_FORMAT = "prior-learner/1"
LATEST = "latest.pt"


def atomic_save(obj: Any, path: str | Path) -> Path:
    """torch.save to a temp file in the same folder, fsync it, rename it over `path`, fsync the folder: a
    crash (SIGKILL, power loss) at any point leaves `path` either the old complete file or the new complete
    one, never a torn one. Temp files that a killed writer left for `path` are removed first. A Ctrl-C
    (SIGINT) that arrives during the write waits for it: the file is written, then KeyboardInterrupt is raised
    (torch's zip writer, interrupted half-way, would turn it into a RuntimeError and an exit code 1)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale_temps(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with _sigint_deferred():
            with open(tmp, "wb") as f:
                torch.save(obj, f)
                f.flush()
                os.fsync(f.fileno())  # the data is on disk before the name points at it
            os.replace(tmp, path)
            _fsync_dir(path.parent)  # and the rename is too
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


@contextmanager
def _sigint_deferred():
    """Hold SIGINT back until the block is done, then deliver it to the handler that was there (in the main
    thread; elsewhere signals cannot be handled and the block runs as it is)."""
    previous = signal.getsignal(signal.SIGINT)
    if threading.current_thread() is not threading.main_thread() or previous is None:  # None: not set from Python
        yield
        return
    pending: list[int] = []
    signal.signal(signal.SIGINT, lambda signum, frame: pending.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if pending:
            if callable(previous):
                previous(signal.SIGINT, None)  # Python's default: raise KeyboardInterrupt
            elif previous == signal.SIG_DFL:
                os.kill(os.getpid(), signal.SIGINT)


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # a platform without directory fds
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _remove_stale_temps(path: Path) -> None:
    """Remove `.<name>.<pid>.tmp` files of writers that are gone (a SIGKILL between write and rename)."""
    for tmp in path.parent.glob(f".{path.name}.*.tmp"):
        pid = tmp.name[len(path.name) + 2:-len(".tmp")]
        if not pid.isdigit() or (int(pid) != os.getpid() and _pid_alive(int(pid))):
            continue  # not ours, or its writer may still be writing (ours is never mid-write here: a pid reused)
        try:
            tmp.unlink()
        except OSError:
            pass


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # alive, another user's
        return True
    return True


MAX_CHECKPOINT_BYTES = 512 << 20  # ours are 3-40 MB; the paper preset's with its optimiser state ≈ 60 MB
REQUIRED_KEYS = {"iteration": (int, float), "actor_state_dict": dict, "learner_config": str, "obs_dims": str}


class CheckpointError(ValueError):
    """A file that is not a loadable PRIOR checkpoint; the message names the file and the reason."""


_TORCH_ADVICE = ("Weights only load failed", "Please file an issue", "Check the documentation", "WeightsUnpickler error")


def _unpickler_reason(err: BaseException) -> str:
    """The line of torch's message that says what is wrong; its advice (turn weights_only off, file an
    issue) left out."""
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    facts = [line for line in lines if not line.startswith(_TORCH_ADVICE)]
    if facts:
        return facts[0][:200]
    return f"{type(err).__name__}: {lines[0][:200]}" if lines else type(err).__name__


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu", *,
                    max_bytes: int = MAX_CHECKPOINT_BYTES) -> dict[str, Any]:
    """A PRIOR learner checkpoint as a dict, or CheckpointError (FileNotFoundError if there is no file)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no checkpoint file {path}")
    if not path.is_file():
        raise CheckpointError(f"{path}: not a checkpoint file")
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(4)
    except OSError as err:
        raise CheckpointError(f"{path}: cannot read it ({err.strerror or err})") from None
    if size > max_bytes:
        raise CheckpointError(f"{path}: {size / 2**20:.0f} MiB, more than a checkpoint may be ({max_bytes >> 20} MiB)")
    if head != b"PK\x03\x04":
        what = "an empty file" if size == 0 else "not a torch checkpoint archive (zip)"
        raise CheckpointError(f"{path}: not a PRIOR checkpoint: {what}")
    try:
        with zipfile.ZipFile(path) as z:
            infos = z.infolist()
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as err:
        raise CheckpointError(f"{path}: a damaged or truncated checkpoint archive ({err})") from None
    if not any(i.filename == "data.pkl" or i.filename.endswith("/data.pkl") for i in infos):
        raise CheckpointError(f"{path}: a zip archive, but not a torch checkpoint (it has no data.pkl)")
    unpacked = sum(i.file_size for i in infos)
    if unpacked > max_bytes:
        raise CheckpointError(f"{path}: unpacks to {unpacked / 2**20:.0f} MiB, more than a checkpoint may be "
                              f"({max_bytes >> 20} MiB)")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as err:
        raise CheckpointError(f"{path}: refused by the weights-only unpickler ({_unpickler_reason(err)})") from None
    except Exception as err:  # noqa: BLE001 - torch's reader and unpickler raise anything on a damaged file
        raise CheckpointError(f"{path}: a damaged or foreign checkpoint ({_unpickler_reason(err)})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        found = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise CheckpointError(f"{path}: a torch file, but not a PRIOR learner checkpoint ({CHECKPOINT_FORMAT}; "
                              f"found {str(found)[:60]!r})")
    bad = [k for k, t in REQUIRED_KEYS.items() if not isinstance(ckpt.get(k), t)]
    if bad:
        raise CheckpointError(f"{path}: a PRIOR checkpoint without a valid {', '.join(bad)}")
    return ckpt


def average_checkpoints(ckpts: list[dict[str, Any]]) -> dict[str, Any]:
    """The mean of checkpoints of one run (weight averaging, as in SWA): float tensors of the actor and
    critic (observation normalisers included) are averaged, everything else is the last one's. PPO's
    adaptive step leaves consecutive checkpoints scattered around the same solution; their mean is a
    steadier policy than any one of them. The optimiser state is dropped."""
    if not ckpts:
        raise ValueError("average_checkpoints: no checkpoints given")
    for key in ("learner_config", "obs_dims"):
        if any(c[key] != ckpts[0][key] for c in ckpts):
            raise ValueError(f"average_checkpoints: the checkpoints differ in {key} (not one run's)")
    out = {k: v for k, v in ckpts[-1].items() if k != "optimizer_state_dict"}
    for part in ("actor_state_dict", "critic_state_dict"):
        states = [c[part] for c in ckpts]
        if any(s.keys() != states[0].keys() for s in states):
            raise ValueError(f"average_checkpoints: the checkpoints' {part} hold different tensors")
        out[part] = {name: (torch.stack([s[name] for s in states]).mean(0) if value.is_floating_point()
                            else value) for name, value in states[-1].items()}
    out["averaged_from"] = ",".join(str(int(c["iteration"])) for c in ckpts)
    return out


def find_checkpoint(path: str | Path) -> Path | None:
    """A checkpoint file as given, or <dir>/checkpoints/latest.pt, or <dir>/latest.pt; None if absent."""
    path = Path(path)
    if path.is_file():
        return path
    for candidate in (path / "checkpoints" / LATEST, path / LATEST):
        if candidate.is_file():
            return candidate
    return None


def actor_from_checkpoint(ckpt: dict[str, Any]) -> tuple[PriorActor, LearnerConfig, ObsDims]:
    """Rebuild the actor (estimator included) with the checkpoint's weights, in eval mode on the CPU."""
    try:
        cfg = LearnerConfig.model_validate_json(ckpt["learner_config"])
        dims = ObsDims.from_json(ckpt["obs_dims"])
        actor = build_actor(dims, cfg)
        actor.load_state_dict(ckpt["actor_state_dict"])
    except (KeyError, TypeError, ValueError, AttributeError, RuntimeError) as err:  # pydantic's ValidationError is a ValueError
        reason = " ".join(str(err).split())[:200]
        raise CheckpointError(f"the checkpoint's actor does not match its learner_config / obs_dims ({reason})") from None
    actor.eval()
    return actor, cfg, dims
