"""A checkpoint from anywhere is loaded safely or refused in one line naming the file: no pickle beyond
torch's weights-only unpickler (a file that would run code is refused and runs nothing), a size limit on
disk and unpacked, and `prior eval --checkpoint` on a foreign, truncated or corrupt file prints that line,
not a traceback."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import torch

from services.learner.serving.checkpoint import CheckpointError, load_checkpoint
from services.learner.serving.shipped import resolve_checkpoint
from tests.sim_server.processes import REPO


class RunsCode:
    def __init__(self, marker: str):
        self.marker = marker

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


@pytest.fixture(scope="module")
def bad_files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("ckpt")
    real = resolve_checkpoint("flat-blind").read_bytes()
    files = {"passwd": Path("/etc/passwd") if Path("/etc/passwd").is_file() else d / "passwd"}
    if not files["passwd"].exists():
        files["passwd"].write_text("root:x:0:0:root:/root:/bin/sh\n")
    for kind in ("truncated", "empty", "foreign_zip", "other_torch", "runs_code", "no_keys", "bad_pickle"):
        files[kind] = d / f"{kind}.pt"
    files["truncated"].write_bytes(real[: len(real) // 2])
    files["empty"].write_bytes(b"")
    with zipfile.ZipFile(files["foreign_zip"], "w") as z:
        z.writestr("README.txt", "not a checkpoint")
    torch.save({"weights": torch.zeros(3)}, files["other_torch"])
    torch.save({"format": "prior-learner/1", "x": RunsCode(str(d / "pwned"))}, files["runs_code"])
    torch.save({"format": "prior-learner/1", "iteration": 1}, files["no_keys"])
    with zipfile.ZipFile(files["other_torch"]) as src, zipfile.ZipFile(files["bad_pickle"], "w") as dst:
        for info in src.infolist():
            data = src.read(info.filename)
            dst.writestr(info, b"\x80\x02garbage." if info.filename.endswith("data.pkl") else data)
    return files


EXPECTED = {
    "passwd": "not a torch checkpoint archive",
    "truncated": "damaged or truncated",
    "empty": "an empty file",
    "foreign_zip": "not a torch checkpoint (it has no data.pkl)",
    "other_torch": "not a PRIOR learner checkpoint",
    "runs_code": "refused by the weights-only unpickler (Trying to load unsupported GLOBAL posix.mkdir",
    "no_keys": "without a valid actor_state_dict, learner_config, obs_dims",
    "bad_pickle": "refused by the weights-only unpickler",
}


@pytest.mark.parametrize("kind", sorted(EXPECTED))
def test_a_bad_checkpoint_is_one_checkpoint_error_naming_the_file(bad_files, kind):
    path = bad_files[kind]
    with pytest.raises(CheckpointError) as err:
        load_checkpoint(path)
    text = str(err.value)
    assert text.startswith(f"{path}: ") and EXPECTED[kind] in text and "\n" not in text, text
    assert not (path.parent / "pwned").exists()  # the payload never ran


def test_the_size_limit_and_the_shipped_policies_load(bad_files):
    shipped = resolve_checkpoint("flat-blind")
    assert load_checkpoint(shipped)["format"] == "prior-learner/1"
    with pytest.raises(CheckpointError, match=r"more than a checkpoint may be \(1 MiB\)"):
        load_checkpoint(shipped, max_bytes=1 << 20)
    with pytest.raises(FileNotFoundError):
        load_checkpoint(bad_files["empty"].parent / "absent.pt")


@pytest.mark.slow  # three `prior eval` processes (torch, MuJoCo): 17 s, 65 s beside a training run
def test_prior_eval_on_foreign_or_damaged_files_prints_one_line(bad_files):
    kinds = ("passwd", "truncated", "foreign_zip")
    procs = {k: subprocess.Popen([sys.executable, "-m", "prior_cli", "eval", "--checkpoint", str(bad_files[k])],
                                 cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for k in kinds}
    for kind, proc in procs.items():
        _, err = proc.communicate(timeout=300)
        err = err.strip()
        assert proc.returncode == 2 and "Traceback" not in err and len(err.splitlines()) == 1, (kind, err[-3000:])
        assert err.startswith(f"prior eval: error: {bad_files[kind]}: ") and EXPECTED[kind] in err, err


def test_motion_files_and_configs_have_size_limits_and_no_pickle_runs(tmp_path, monkeypatch):
    import pickle

    import numpy as np

    from prior_common.config import ConfigError, presets
    from prior_common.gait import loaders

    clip = {"fps": 50.0, "root_pos": np.zeros((10, 3)), "root_rot": np.tile([0, 0, 0, 1.0], (10, 1)),
            "dof_pos": np.zeros((10, 12))}
    np.savez(tmp_path / "clip.npz", **clip)
    (tmp_path / "clip.pkl").write_bytes(pickle.dumps(clip))
    (tmp_path / "evil.pkl").write_bytes(pickle.dumps(RunsCode(str(tmp_path / "pwned"))))
    assert loaders.load_motion(tmp_path / "clip.npz").leg_dof_pos.shape == (10, 12)
    assert loaders.load_motion(tmp_path / "clip.pkl").fps == 50.0
    with pytest.raises(loaders.UnsafePickleError):
        loaders.load_motion(tmp_path / "evil.pkl")
    assert not (tmp_path / "pwned").exists()
    monkeypatch.setattr(loaders, "MAX_MOTION_BYTES", 512)
    for name in ("clip.npz", "clip.pkl"):
        with pytest.raises(ValueError, match="more than a motion file may be"):
            loaders.load_motion(tmp_path / name)
    big = tmp_path / "big.yaml"
    big.write_text("name: big\n" + "# padding\n" * (presets.MAX_CONFIG_BYTES // 10 + 1))
    with pytest.raises(ConfigError, match="larger than a config file may be"):
        presets.load_preset(str(big))
