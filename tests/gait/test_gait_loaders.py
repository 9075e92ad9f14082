import builtins
import json
import os
import pickle

import numpy as np
import pytest

from tests.gait.conftest import synthetic_walk
from prior_common.gait.build import build_library
from prior_common.gait.config import SHIPPED_LIBRARY, SHIPPED_SOURCE, GaitConfig
from prior_common.gait.loaders import (
    UnsafePickleError, load_gmr_pickle, load_motion, load_schwartz, restricted_loads,
)
from prior_common.gait.templates import GaitLibrary, libraries_equal
from prior_common.robot.constants import LEG_JOINT_NAMES


class _CallsOsSystem:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


class _CallsEval:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return builtins.eval, (f"open({str(self.marker)!r}, 'w').write('pwned')",)


@pytest.mark.parametrize("payload_cls", [_CallsOsSystem, _CallsEval])
def test_restricted_unpickler_refuses_function_calls(tmp_path, payload_cls):
    marker = tmp_path / "side_effect"
    data = pickle.dumps({"fps": 30, "dof_pos": np.zeros((3, 12)), "x": payload_cls(marker)})
    path = tmp_path / "evil.pkl"
    path.write_bytes(data)
    with pytest.raises(UnsafePickleError, match="refusing to load"):
        load_gmr_pickle(path)
    assert not marker.exists()


def test_restricted_unpickler_refuses_other_objects():
    for bad in (np.array([1, "a"], dtype=object), np.ma.masked_array([1.0, 2.0]), {1, 2}, range(3)):
        with pytest.raises(UnsafePickleError):
            restricted_loads(pickle.dumps(bad))
    hand_made = (
        b"cnumpy\ndtype\n}b.",  # BUILD (set attributes) on an allowed global
        b"cnumpy\nndarray\n(K\x03tR.",  # call numpy.ndarray directly
        b"cnumpy._core.multiarray\n_reconstruct\n(cnumpy\nndarray\n(J\x00\xe1\xf5\x05tC\x01btR.",  # huge shape
    )
    for data in hand_made:
        with pytest.raises(UnsafePickleError):
            restricted_loads(data)


@pytest.mark.parametrize("protocol", [2, 4, 5])
def test_restricted_unpickler_admits_plain_data(protocol):
    obj = {"a": np.arange(6.0).reshape(2, 3), "b": [1, 2.5, "s", None, (True, b"x")],
           "c": np.float32(3.0), "d": np.asfortranarray(np.ones((2, 2), np.int16)), "e": np.array(["x", "yz"])}
    out = restricted_loads(pickle.dumps(obj, protocol=protocol))
    assert out["b"] == obj["b"] and out["c"] == 3.0 and out["d"].flags.writeable
    for k in ("a", "d", "e"):
        assert np.array_equal(out[k], obj[k]) and out[k].dtype == obj[k].dtype


def test_gmr_pickle_and_npz_load_and_build(tmp_path, shipped_library):
    free = shipped_library.walks[2]
    clip = synthetic_walk(free)
    pkl = tmp_path / "walk_free.pkl"
    pkl.write_bytes(pickle.dumps(clip))
    order = np.random.default_rng(0).permutation(12)
    npz = tmp_path / "walk_free_named.npz"
    np.savez(npz, fps=clip["fps"], root_pos=clip["root_pos"], root_rot=clip["root_rot"],
             dof_pos=clip["dof_pos"][:, order], joint_names=np.array(LEG_JOINT_NAMES)[order])
    a, b = load_motion(pkl), load_motion(npz)
    assert np.array_equal(a.leg_dof_pos, b.leg_dof_pos) and a.leg_dof_pos.shape[1] == 12

    slow = shipped_library.walks[0]
    pkl_slow = tmp_path / "walk_slow.pkl"
    pkl_slow.write_bytes(pickle.dumps(synthetic_walk(slow, seed=1)))
    lib = build_library([pkl_slow, npz], tmp_path / "lib.npz")
    assert [t.name for t in lib.walks] == ["walk_slow", "walk_free_named"]
    assert libraries_equal(lib, GaitLibrary.load(tmp_path / "lib.npz"))
    for got, ref in zip(lib.walks, (slow, free)):
        assert abs(got.period - ref.period) < 0.02  # one frame at 100 fps, plus rounding
        np.testing.assert_allclose(got.theta[0], got.theta[-1], atol=1e-6)
        err = min(np.abs(np.roll(got.theta[:-1], s, 0) - ref.theta[:-1]).max() for s in range(-5, 6))
        assert err < 0.06  # the 2nd cycle of the clip is the template again, up to filtering
        assert 0.4 < got.stance_ratio < 0.75 and got.nominal_speed > 0.2


def test_library_file_matches_rebuild(tmp_path):
    shipped = GaitLibrary.load(SHIPPED_LIBRARY)
    rebuilt = build_library(SHIPPED_SOURCE, tmp_path / "rebuilt.npz")
    assert libraries_equal(shipped, rebuilt)
    assert libraries_equal(shipped, GaitLibrary.load(tmp_path / "rebuilt.npz"))
    assert shipped.source == "Schwartz2008.json"
    assert [t.name for t in shipped.all] == ["stand", "VerySlow", "Slow", "Free", "Fast", "VeryFast"]


def test_schwartz_mapping_matches_readme_figures():
    cfg = GaitConfig()
    clips = {c.name: c for c in load_schwartz(SHIPPED_SOURCE, cfg)}
    j = {n: i for i, n in enumerate(LEG_JOINT_NAMES)}
    raw = json.loads(SHIPPED_SOURCE.read_text())["Schwartz2008"]
    for name, peak_deg in (("VerySlow", 45), ("Free", 59), ("VeryFast", 62)):
        knee = clips[name].theta[:, j["left_knee"]]
        swing_amp = np.degrees(knee.max() - knee.min())
        rows = np.array(raw[name]["KneeAngles"]["X"])
        assert abs(np.degrees(knee.max() - knee[0]) - (peak_deg - rows[0, 1:].mean())) < 1.5, name
        assert swing_amp > 35
    free = clips["Free"]
    knee_l, knee_r = free.theta[:, j["left_knee"]], free.theta[:, j["right_knee"]]
    assert abs(np.argmax(knee_l) / 50 - 0.72) < 0.03 and abs(np.argmax(knee_r) / 50 - 0.22) < 0.03
    assert free.theta[0, j["left_hip_pitch"]] < free.theta[25, j["left_hip_pitch"]]  # flexed forward at heel strike
    rhos = [clips[n].stance_ratio for n in ("VerySlow", "Slow", "Free", "Fast", "VeryFast")]
    assert all(0.55 < r < 0.72 for r in rhos) and np.all(np.diff(rhos) < 0)
    assert np.isclose(free.nominal_speed, 0.43 * np.sqrt(9.81 * 0.6))  # v* · sqrt(g L)
    assert np.isclose(free.period, 3.6 * np.sqrt(0.6 / 9.81))  # T* · sqrt(L / g)
