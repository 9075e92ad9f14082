"""Motion input: retargeted robot clips (GMR .pkl, .npz) and the Schwartz 2008 normative data.

GMR format: a dict with fps, root_pos (T, 3), root_rot (T, 4, quaternion xyzw), dof_pos
(T, n) in the robot's joint order; optional joint_names (n,) to pick the leg joints by name
(without it n must be 23 = JOINT_NAMES or 12 = LEG_JOINT_NAMES). Pickles are read with
RestrictedUnpickler: it admits dicts, lists, tuples, numbers, strings, bytes, None and numpy
arrays/scalars of non-object dtype. The only globals it resolves are numpy's ndarray/dtype
reconstruction helpers (and protocol 2's latin1 bytes constructor), each mapped to a checked
wrapper that refuses to be modified; nothing named in the file is ever imported, so a
payload that would call a function fails before anything runs.

Schwartz 2008 → Z1 joint map (angles in degrees in the file, radians out), per speed bin:

    left_hip_pitch   = −s_sag · HipAngles.X  (flexion)        + o_hip
    left_knee        = +s_sag · KneeAngles.X (flexion)        + o_knee
    left_ankle_pitch = −s_sag · AnkleAngles.X (dorsiflexion)  + o_ankle
    left_hip_roll    = −s_fr  · (HipAngles.Y − its mean)      (adduction positive in the file)
    left_hip_yaw     = −s_tr  · (HipAngles.Z − its mean)      (internal rotation positive)
    left_ankle_roll  = −left_hip_roll                        (keeps the sole level, frontal plane)

The right leg uses the same curves half a cycle later with the roll and yaw signs flipped
(positive roll/yaw move either foot toward +y/+z; a right adduction is +roll). Knee
varus/valgus and rotation and the pelvis angles have no Z1 joint and are dropped (the pelvis
rates become ω). Sagittal offsets o are one set for all bins: they put the mean over single
support (opposite toe-off to opposite heel strike) of the middle bin on DEFAULT_POSE, whose
hip_pitch + knee + ankle_pitch = 0 is the flat-foot condition with a level pelvis.

Stance: the file starts each cycle at initial contact; toe-off is taken toe_off_lead before
the swing-phase plantarflexion peak (parabolic sub-sample fit in 40–90 % of the cycle), so
ρ = toe-off phase, left stance μ = ρ/2, σ = ρ/2, right μ = 0.5 + ρ/2.
"""

from __future__ import annotations

import io
import json
import pickle
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from prior_common.gait.config import GaitConfig
from prior_common.gait.preprocess import close_cycle, periodic_derivative
from prior_common.robot.constants import DEFAULT_POSE, JOINT_NAMES, LEG_JOINT_NAMES

# ---- restricted unpickler -------------------------------------------------------------------

try:  # numpy >= 2
    from numpy._core.multiarray import _reconstruct as _np_reconstruct, scalar as _np_scalar
except ImportError:  # pragma: no cover - numpy 1.x
    from numpy.core.multiarray import _reconstruct as _np_reconstruct, scalar as _np_scalar


class UnsafePickleError(pickle.UnpicklingError):
    """The pickle names something outside the allowed data types."""


class _Allowed:
    """A resolved global: calls `fn`, and refuses BUILD (__setstate__) and attribute writes."""

    __slots__ = ("_fn",)

    def __init__(self, fn):
        object.__setattr__(self, "_fn", fn)

    def __call__(self, *args):
        if self._fn is None:
            raise UnsafePickleError("numpy.ndarray may only appear as the subtype of _reconstruct")
        return self._fn(*args)

    def __setstate__(self, state):
        raise UnsafePickleError("BUILD on an allowed global is not allowed")

    def __setattr__(self, name, value):
        raise UnsafePickleError("allowed globals are read-only")


_NDARRAY = _Allowed(None)  # stands in for numpy.ndarray: usable only as _reconstruct's subtype


def _check_dtype(dt) -> np.dtype:
    dt = dt if isinstance(dt, np.dtype) else np.dtype(dt)
    if dt.hasobject:
        raise UnsafePickleError("object-dtype numpy data is not allowed in motion pickles")
    return dt


def _safe_dtype(obj, align=False, copy=False):
    return _check_dtype(np.dtype(obj, align, copy))


def _safe_reconstruct(subtype, shape, dtype_code):
    if subtype is not _NDARRAY or tuple(shape) != (0,):
        raise UnsafePickleError("numpy _reconstruct is only allowed as ndarray.__reduce__ writes it")
    _check_dtype(dtype_code if not isinstance(dtype_code, bytes) else dtype_code.decode("latin1"))
    return _np_reconstruct(np.ndarray, shape, dtype_code)


def _safe_scalar(dtype, data):
    return _np_scalar(_check_dtype(dtype), data)


def _safe_frombuffer(buf, dtype, shape, order):
    if order not in ("C", "F"):
        raise UnsafePickleError(f"bad array order {order!r}")
    return np.frombuffer(buf, dtype=_check_dtype(dtype)).reshape(shape, order=order).copy()


def _latin1_bytes(text, encoding="latin1"):
    """Pickle protocols 0-2 spell bytes as _codecs.encode(text, 'latin1'); nothing else is allowed."""
    if not isinstance(text, str) or encoding not in ("latin1", "latin-1"):
        raise UnsafePickleError("_codecs.encode is only allowed as protocol-2 bytes (latin1)")
    return text.encode("latin1")


_NUMPY_HELPERS = {"_reconstruct": _safe_reconstruct, "scalar": _safe_scalar, "_frombuffer": _safe_frombuffer}
_ALLOWED_GLOBALS = {
    ("_codecs", "encode"): _Allowed(_latin1_bytes),
    ("numpy", "ndarray"): _NDARRAY,
    ("numpy", "dtype"): _Allowed(_safe_dtype),
    **{(f"numpy.{pkg}.{mod}", name): _Allowed(fn)
       for pkg in ("_core", "core")
       for mod, names in (("multiarray", ("_reconstruct", "scalar")), ("numeric", ("_frombuffer",)))
       for name, fn in _NUMPY_HELPERS.items() if name in names},
}
_PLAIN_TYPES = (str, bytes, int, float, bool, complex, type(None), np.generic)


class RestrictedUnpickler(pickle.Unpickler):
    def find_class(self, module, name):
        try:
            return _ALLOWED_GLOBALS[(module, name)]
        except KeyError:
            raise UnsafePickleError(
                f"refusing to load {module}.{name}: motion pickles may hold only dicts, lists, "
                "tuples, numbers, strings and numpy arrays"
            ) from None

    def persistent_load(self, pid):
        raise UnsafePickleError("persistent ids are not allowed in motion pickles")


def _check_plain(obj, depth=0):
    if depth > 32:
        raise UnsafePickleError("pickle nesting too deep")
    if isinstance(obj, dict):
        for k, v in obj.items():
            _check_plain(k, depth + 1)
            _check_plain(v, depth + 1)
    elif isinstance(obj, (list, tuple)):
        for v in obj:
            _check_plain(v, depth + 1)
    elif isinstance(obj, np.ndarray):
        if type(obj) is not np.ndarray or obj.dtype.hasobject:
            raise UnsafePickleError("only plain numeric/string numpy arrays are allowed")
    elif not isinstance(obj, _PLAIN_TYPES):
        raise UnsafePickleError(f"type {type(obj).__name__} is not allowed in motion pickles")


def restricted_loads(data: bytes):
    """Unpickle plain data (see module doc); raises UnsafePickleError for anything else."""
    obj = RestrictedUnpickler(io.BytesIO(data)).load()
    _check_plain(obj)
    return obj


# ---- retargeted clips -----------------------------------------------------------------------

@dataclass(frozen=True)
class MotionClip:
    name: str
    fps: float
    root_pos: np.ndarray  # (T, 3) m, world
    root_rot: np.ndarray  # (T, 4) xyzw, world
    leg_dof_pos: np.ndarray  # (T, 12) rad, LEG_JOINT_NAMES order


def _leg_columns(n: int, joint_names) -> list[int]:
    if joint_names is not None:
        names = [str(j) for j in joint_names]
        missing = [j for j in LEG_JOINT_NAMES if j not in names]
        if missing:
            raise ValueError(f"joint_names lacks leg joints {missing}")
        return [names.index(j) for j in LEG_JOINT_NAMES]
    if n in (len(JOINT_NAMES), len(LEG_JOINT_NAMES)):
        return list(range(len(LEG_JOINT_NAMES)))  # the legs lead JOINT_NAMES
    raise ValueError(f"dof_pos has {n} columns: give joint_names, or use the 23 or 12 Z1 joints in order")


def motion_clip_from_dict(d, name: str) -> MotionClip:
    if not isinstance(d, dict):
        raise ValueError(f"{name}: expected a dict with fps, root_pos, root_rot, dof_pos")
    missing = [k for k in ("fps", "root_pos", "root_rot", "dof_pos") if k not in d]
    if missing:
        raise ValueError(f"{name}: missing fields {missing}")
    fps = float(np.asarray(d["fps"]))
    root_pos = np.asarray(d["root_pos"], float)
    root_rot = np.asarray(d["root_rot"], float)
    dof = np.asarray(d["dof_pos"], float)
    t = dof.shape[0]
    if not (fps > 0 and dof.ndim == 2 and root_pos.shape == (t, 3) and root_rot.shape == (t, 4)):
        raise ValueError(f"{name}: need fps > 0, root_pos (T,3), root_rot (T,4), dof_pos (T,n); "
                         f"got fps={fps}, {root_pos.shape}, {root_rot.shape}, {dof.shape}")
    if not all(np.isfinite(a).all() for a in (root_pos, root_rot, dof)):
        raise ValueError(f"{name}: non-finite values")
    cols = _leg_columns(dof.shape[1], d.get("joint_names"))
    return MotionClip(name, fps, root_pos, root_rot, dof[:, cols])


MAX_MOTION_BYTES = 64 << 20  # a clip of minutes at 50 Hz is a few MB; the limit holds on disk and unpacked


def check_motion_size(path: Path) -> None:
    """ValueError if a motion file (or an .npz's unpacked members) is larger than MAX_MOTION_BYTES."""
    import zipfile

    size = path.stat().st_size
    if size > MAX_MOTION_BYTES:
        raise ValueError(f"{path}: {size >> 20} MiB, more than a motion file may be ({MAX_MOTION_BYTES >> 20} MiB)")
    if zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as z:
            unpacked = sum(i.file_size for i in z.infolist())
        if unpacked > MAX_MOTION_BYTES:
            raise ValueError(f"{path}: unpacks to {unpacked >> 20} MiB, more than a motion file may be "
                             f"({MAX_MOTION_BYTES >> 20} MiB)")


def load_gmr_pickle(path: str | Path) -> MotionClip:
    path = Path(path)
    check_motion_size(path)
    return motion_clip_from_dict(restricted_loads(path.read_bytes()), path.stem)


def load_motion_npz(path: str | Path) -> MotionClip:
    path = Path(path)
    check_motion_size(path)
    with np.load(path, allow_pickle=False) as z:
        return motion_clip_from_dict({k: z[k] for k in z.files}, path.stem)


def load_motion(path: str | Path) -> MotionClip:
    suffix = Path(path).suffix.lower()
    if suffix in (".pkl", ".pickle"):
        return load_gmr_pickle(path)
    if suffix == ".npz":
        return load_motion_npz(path)
    raise ValueError(f"{path}: motion clips are .pkl (GMR) or .npz")


# ---- Schwartz 2008 normative data ------------------------------------------------------------

@dataclass(frozen=True)
class CycleClip:
    """One robot-space gait cycle, uniform in phase, ends included (M+1 samples)."""

    name: str
    nominal_speed: float  # m/s
    period: float  # s
    theta: np.ndarray  # (M+1, 12) rad
    v: np.ndarray  # (M+1, 3) m/s
    omega: np.ndarray  # (M+1, 3) rad/s
    contact_mu: tuple[float, float]
    contact_sigma: tuple[float, float]

    @property
    def stance_ratio(self) -> float:
        return 2.0 * float(np.mean(self.contact_sigma))


def _mean_curve(bin_data, quantity, axis) -> np.ndarray:
    rows = np.asarray(bin_data[quantity][axis], float)
    if rows.shape[1] != 3 or not np.allclose(np.diff(rows[:, 0]), rows[1, 0] - rows[0, 0]):
        raise ValueError(f"{quantity}.{axis}: expected uniform rows [percent, low, high]")
    return 0.5 * (rows[:, 1] + rows[:, 2])


def toe_off_phase(ankle_dorsiflexion: np.ndarray, lead: float) -> float:
    """Toe-off = `lead` before the plantarflexion peak in 40–90 % of the cycle."""
    n = ankle_dorsiflexion.size - 1
    lo, hi = int(0.4 * n), int(0.9 * n)
    k = lo + int(np.argmin(ankle_dorsiflexion[lo:hi + 1]))
    a, b, c = ankle_dorsiflexion[k - 1:k + 2]
    denom = a - 2 * b + c
    frac = 0.5 * (a - c) / denom if denom > 0 else 0.0
    return (k + frac) / n - lead


def _single_support_mean(x: np.ndarray, rho: float) -> np.ndarray:
    phase = np.linspace(0.0, 1.0, x.shape[0])
    sel = (phase >= rho - 0.5) & (phase <= 0.5)
    return x[sel].mean(axis=0)


def load_schwartz(path: str | Path, cfg: GaitConfig) -> list[CycleClip]:
    """Robot-space cycles, one per speed bin (slow to fast), mapped as in the module doc."""
    check_motion_size(Path(path))
    data = json.loads(Path(path).read_text())["Schwartz2008"]
    h = cfg.human
    leg = cfg.robot_leg_length_m
    deg = np.pi / 180.0
    raw = []
    for b in h.speed_bins:
        d = data[b.name]
        hip_x, knee_x, ank_x = (_mean_curve(d, q, "X") * deg for q in ("HipAngles", "KneeAngles", "AnkleAngles"))
        hip_y, hip_z = (_mean_curve(d, "HipAngles", a) * deg for a in ("Y", "Z"))
        pelvis = np.stack([_mean_curve(d, "PelvisAngles", a) * deg for a in ("Y", "X", "Z")], axis=1)
        sagittal = np.stack([-hip_x, knee_x, -ank_x], axis=1) * h.sagittal_scale
        roll = -h.frontal_scale * (hip_y - hip_y.mean())
        yaw = -h.transverse_scale * (hip_z - hip_z.mean())
        rho = toe_off_phase(ank_x / deg, h.toe_off_lead)
        raw.append((b, sagittal, roll, yaw, pelvis, rho))

    ref_sag, ref_rho = raw[len(raw) // 2][1], raw[len(raw) // 2][5]
    default = np.array([DEFAULT_POSE.get(f"left_{j}", 0.0) for j in ("hip_pitch", "knee", "ankle_pitch")])
    offset = default - _single_support_mean(ref_sag, ref_rho)

    clips = []
    for b, sagittal, roll, yaw, pelvis, rho in raw:
        sag = sagittal + offset
        left = close_cycle(np.stack([sag[:, 0], roll, yaw, sag[:, 1], sag[:, 2], -roll], axis=1))
        half = (left.shape[0] - 1) // 2  # the rows include 100 %: shift the periodic part
        body = left[:-1]
        right = np.roll(body, half, axis=0) * np.array([1, -1, -1, 1, 1, -1])
        right = np.concatenate([right, right[:1]], axis=0)
        theta = np.concatenate([left, right], axis=1)

        speed = b.v_star * np.sqrt(h.gravity * leg)
        period = b.period_star * np.sqrt(leg / h.gravity)
        rates = periodic_derivative(close_cycle(pelvis), period)  # obliquity, tilt, rotation rates
        omega = np.stack([rates[:, 0], rates[:, 1], -rates[:, 2]], axis=1)
        v = np.tile([speed, 0.0, 0.0], (theta.shape[0], 1))
        clips.append(CycleClip(
            name=b.name, nominal_speed=float(speed), period=float(period), theta=theta, v=v, omega=omega,
            contact_mu=(rho / 2, np.mod(0.5 + rho / 2, 1.0)), contact_sigma=(rho / 2, rho / 2),
        ))
    return clips
