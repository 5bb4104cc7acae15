"""Helpers every reader and writer shares: strict column loading, stream checks, atomic folders.

Readers turn every problem with a file into one :class:`DataFormatError` naming the file and
the field, so that ``xionet-sim data convert`` can print one line and leave nothing behind.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ...errors import DataFormatError, StoreError
from ..store import usual_mode

G_STANDARD = 9.80665
"""Standard gravity (m/s^2) used to convert accelerometers that report units of g."""


def load_columns(path: Path, columns: int | tuple[int, ...], field: str, delimiter: str | None = None,
                 skiprows: int = 0, min_rows: int = 2) -> np.ndarray:
    """Load a numeric text table, insisting on the column count(s) ``columns``.

    Raises DataFormatError for a missing file, unparsable text, a wrong column count or too
    few rows. Non-finite values are left for :func:`check_finite` so that it can say where.
    """
    path = Path(path)
    if not path.is_file():
        raise DataFormatError(path, field, "file missing")
    try:
        with np.errstate(all="ignore"):
            data = np.loadtxt(path, delimiter=delimiter, skiprows=skiprows, ndmin=2, dtype=np.float64)
    except ValueError as exc:
        raise DataFormatError(path, field, f"not a numeric table ({str(exc).splitlines()[0]})") from None
    allowed = (columns,) if isinstance(columns, int) else tuple(columns)
    if data.shape[0] < min_rows:
        raise DataFormatError(path, field, f"has {data.shape[0]} row(s), expected at least {min_rows}")
    if data.shape[1] not in allowed:
        want = " or ".join(str(c) for c in allowed)
        raise DataFormatError(path, field, f"has {data.shape[1]} columns, expected {want}")
    return data


def check_finite(path: Path, field: str, values: np.ndarray) -> None:
    """Raise if any value is NaN or infinite, naming the first bad row."""
    values = np.asarray(values, dtype=float)
    bad = ~np.isfinite(values.reshape(values.shape[0], -1)).all(axis=1)
    if bad.any():
        raise DataFormatError(path, field, f"{int(bad.sum())} non-finite row(s) (NaN/Inf), first at row {int(np.flatnonzero(bad)[0])}")


def check_increasing(path: Path, field: str, t: np.ndarray) -> None:
    """Raise unless timestamps are finite and strictly increasing."""
    t = np.asarray(t, dtype=float)
    check_finite(path, field, t.reshape(-1, 1))
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.flatnonzero(dt <= 0)[0])
        kind = "duplicate" if dt[k] == 0 else "decreasing"
        raise DataFormatError(path, field, f"timestamps not strictly increasing: {kind} at row {k + 1} ({t[k]:.6f} -> {t[k + 1]:.6f})")


def check_shape(path: Path, field: str, values: np.ndarray, width: int, rows: int | None = None) -> np.ndarray:
    values = np.asarray(values)
    if values.ndim != 2 or values.shape[1] != width or (rows is not None and values.shape[0] != rows):
        want = f"({rows if rows is not None else 'N'}, {width})"
        raise DataFormatError(path, field, f"has shape {values.shape}, expected {want}")
    return values


def check_unit_quaternions(path: Path, field: str, q: np.ndarray, tol: float = 1e-2) -> None:
    """Quaternions stored by a dataset must be unit norm (to ``tol``; text files round them)."""
    q = np.asarray(q, dtype=float)
    finite = np.isfinite(q).all(axis=1)
    err = np.abs(np.linalg.norm(q[finite], axis=1) - 1.0)
    if err.size and err.max() > tol:
        k = int(np.flatnonzero(finite)[int(np.argmax(err))])
        raise DataFormatError(path, field, f"quaternion at row {k} has norm {np.linalg.norm(q[k]):.4f}, expected 1")


GRAVITY_STATIC_BAND = (0.8 * G_STANDARD, 1.25 * G_STANDARD)
"""Quasi-static |accel| (m/s^2) a correct accelerometer reads: gravity, within calibration error."""
GRAVITY_MOVING_BAND = (0.8 * G_STANDARD, 6.0 * G_STANDARD)
"""Mean |accel| (m/s^2) of a recording with no still stretch: at least ~|g|, and human or legged
motion does not average 6 g (running in hand averages ~1.5-2.5 g)."""


def check_gravity_units(path: Path, field: str, t: np.ndarray, accel: np.ndarray, gyro: np.ndarray | None) -> None:
    """Raise unless the accelerometer (after the reader's unit conversion) sees gravity in m/s^2.

    Rests on :func:`~xionet_sim.data.sequence.estimate_gravity`, never on the median |accel|,
    which running legitimately lifts to 20+ m/s^2.
    """
    from ..sequence import estimate_gravity

    est = estimate_gravity(t, accel, gyro)
    lo, hi = GRAVITY_STATIC_BAND if est.source == "quasi-static" else GRAVITY_MOVING_BAND
    if not lo <= est.value <= hi:
        raise DataFormatError(path, field, f"gravity estimated as {est.value:.3f} m/s^2 after unit conversion "
                                           f"({est.describe()}); expected {lo:.1f}-{hi:.1f} (wrong units?)")


def gaps_of(t: np.ndarray, sensor: str, gap_factor: float = 5.0) -> list[dict]:
    """Gaps (steps above ``gap_factor`` x the median step) in one sensor stream, as JSON."""
    from ..sequence import find_gaps

    return [{"sensor": sensor, "start_s": round(a, 6), "end_s": round(b, 6), "length_s": round(b - a, 6)}
            for a, b in find_gaps(t, None, gap_factor)]


def velocity_per_stretch(t: np.ndarray, p: np.ndarray, max_gap_s: float) -> np.ndarray:
    """Central differences of positions per stretch of tracking (steps up to ``max_gap_s``);
    NaN at lost frames and lone samples, never a difference across a hole."""
    v = np.full_like(p, np.nan)
    idx = np.flatnonzero(np.isfinite(p).all(axis=1))
    if idx.size < 2:
        return v
    tt = t[idx]
    for seg in np.split(np.arange(idx.size), np.flatnonzero(np.diff(tt) > max_gap_s) + 1):
        if seg.size >= 2:
            v[idx[seg]] = np.gradient(p[idx[seg]], tt[seg], axis=0)
    return v


def carry_pose(p: np.ndarray, q: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose of a rigidly attached frame S from the pose (p, q) of frame B and ``T = T_BS``
    (4x4, S in B): ``p_S = p_B + R_B t``, ``q_S = q_B * q_BS``. Rows with NaN stay NaN."""
    from ... import frames

    p, q = np.asarray(p, dtype=float), np.asarray(q, dtype=float)
    ok = np.isfinite(p).all(axis=1) & np.isfinite(q).all(axis=1)
    p_out, q_out = np.full_like(p, np.nan), np.full_like(q, np.nan)
    n = int(ok.sum())
    p_out[ok] = p[ok] + frames.rotate(q[ok], np.tile(T[:3, 3], (n, 1)))
    q_out[ok] = frames.normalize(frames.quat_multiply(q[ok], np.tile(frames.rotmat_to_quat(T[:3, :3]), (n, 1))))
    return p_out, q_out


def overlap(*spans: tuple[float, float]) -> tuple[float, float]:
    lo = max(s[0] for s in spans)
    hi = min(s[1] for s in spans)
    return lo, hi


@contextlib.contextmanager
def atomic_dir(out_dir: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary folder beside ``out_dir``; rename it onto ``out_dir`` on success.

    ``out_dir`` must not exist yet (or be an empty folder): a writer never mixes its output
    with files it did not write. On any failure the temporary folder is removed.
    """
    out_dir = Path(out_dir)
    if out_dir.exists():
        if not out_dir.is_dir() or any(out_dir.iterdir()):
            raise StoreError(f"{out_dir}: already exists and is not empty; choose a new output folder")
        out_dir.rmdir()
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".partial", dir=out_dir.parent))
    try:
        yield tmp
        usual_mode(tmp)
        os.replace(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def read_with_splits(units, read_one, splits: dict[str, str]) -> list:
    """``read_one(unit)`` for every unit, each sequence marked with the split its dataset's own
    list declares (RoNIN's and TLIO's train/val/test lists), where it declares one."""
    out = []
    for unit in units:
        seq = read_one(unit)
        if seq.name in splits:
            seq.meta["split"] = splits[seq.name]
        out.append(seq)
    return out


def sequence_name(path: Path) -> str:
    """A store-safe sequence name from a folder name (no path separators or spaces)."""
    name = Path(path).name
    return "".join(c if (c.isalnum() or c in "-_.") else "_" for c in name)
