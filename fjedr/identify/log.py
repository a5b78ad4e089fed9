"""Reading and checking a rig's log for identification.

A log is a CSV table with a header: ``time`` (s), ``u[i]`` (the commanded voltage, V,
held over each sample), ``theta[i]`` and ``theta_m[i]`` (measured link and motor-side
angles, rad), optionally ``i_a[i]`` (A).  ``columns`` maps other names to ours
(``{"theta[1]": "arm_angle"}``) and ``units="deg"`` converts the angle columns.

Every problem raises one :class:`LogError` (a :class:`fjedr.params.ParamError`: one line
naming the file, the column or row, the value and the rule; exit code 2 on the command
line): a missing file or column, a non-numeric or non-finite entry, a time column that
is not uniform, a log too short to identify from, a saturated or unexcited input, or
angles that do not move.
"""
from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path

import numpy as np

from ..core.limits import MAX_SAMPLES
from ..core.params import ParamError, joint_vector

__all__ = ["Log", "LogError", "read_log", "parse_columns", "check_excitation", "quantum_of", "MIN_SAMPLES",
           "TIME_JITTER", "MAX_SATURATED", "UNITS"]

MIN_SAMPLES = 500
"""Fewest samples a log needs (5 s at 100 Hz): several periods of the slowest mode of the shipped models."""

TIME_JITTER = 1e-3
"""Largest deviation of a time step from the mean step, as a fraction of it (a uniform grid is required)."""

MAX_SATURATED = 0.02
"""Largest share of samples whose command is at the amplifier limit (|u| >= u_max): beyond, eq. (4)
clips what the model is fitted on, and the log says little about the plant."""

UNITS = {"rad": 1.0, "deg": math.pi / 180.0}
"""Angle units of a log and their factor to rad."""


class LogError(ParamError):
    """A log that cannot be identified from: names the file, the column or row, the value and the rule."""


@dataclasses.dataclass
class Log:
    """A checked log: uniform samples t_k = t_0 + k ts.

    ``u`` (N, n) in V, ``theta`` and ``theta_m`` (N, n) in rad (motor side of r),
    ``i_a`` (N, n) in A or None, ``source`` the file.
    """

    time: np.ndarray
    u: np.ndarray
    theta: np.ndarray
    theta_m: np.ndarray
    i_a: np.ndarray | None = None
    source: str = "<log>"

    @property
    def n(self) -> int:
        return self.u.shape[1]

    @property
    def ts(self) -> float:
        """Sample time, s."""
        return float((self.time[-1] - self.time[0]) / (self.time.size - 1))

    @property
    def y(self) -> np.ndarray:
        """Outputs (N, 2n): theta then theta_m."""
        return np.hstack((self.theta, self.theta_m))

    def segment(self, start: int, stop: int) -> "Log":
        """Rows start..stop-1 as a log of their own."""
        ia = None if self.i_a is None else self.i_a[start:stop]
        return Log(self.time[start:stop], self.u[start:stop], self.theta[start:stop], self.theta_m[start:stop], ia,
                   f"{self.source}[rows {start}-{stop - 1}]")


def parse_columns(text: str | None) -> dict[str, str]:
    """``"theta[1]=arm,u[1]=volts"`` -> {"theta[1]": "arm", "u[1]": "volts"} (our name = the log's name)."""
    out: dict[str, str] = {}
    for part in (text or "").split(","):
        if not part.strip():
            continue
        ours, eq, theirs = part.partition("=")
        if not eq or not ours.strip() or not theirs.strip():
            raise LogError("--columns", "--columns", part, "each entry must be OURS=THEIRS, e.g. theta[1]=arm_angle")
        out[ours.strip()] = theirs.strip()
    return out


def _read_table(path: Path) -> tuple[list[str], np.ndarray]:
    try:
        if path.is_dir():
            raise LogError(path, "<file>", str(path), "is a directory, not a CSV log")
        with open(path, newline="", encoding="utf-8") as fh:
            rows = csv.reader(row for row in fh if not row.startswith("#"))
            try:
                header = [h.strip() for h in next(rows)]
            except StopIteration:
                raise LogError(path, "<file>", str(path), "is empty (a CSV log with a header row is expected)") from None
            data = []
            for k, row in enumerate(rows):
                if not row:
                    continue
                if len(data) >= MAX_SAMPLES:
                    raise LogError(path, "<rows>", len(data) + 1, f"more than {MAX_SAMPLES} samples (the limit of "
                                   "fjedr.limits.MAX_SAMPLES)")
                if len(row) != len(header):
                    raise LogError(path, f"row {k + 2}", len(row), f"has {len(row)} fields, the header has "
                                   f"{len(header)}")
                data.append(row)
    except FileNotFoundError:
        raise LogError(path, "<file>", str(path), "file not found") from None
    except UnicodeDecodeError as exc:
        raise LogError(path, "<file>", str(path), f"is not a UTF-8 text file (byte {exc.start})") from None
    return header, data


def _numbers(path, name: str, col: list[str], row0: int = 2) -> np.ndarray:
    out = np.empty(len(col))
    for k, text in enumerate(col):
        try:
            out[k] = float(text)
        except ValueError:
            raise LogError(path, f"{name} (row {k + row0})", text, "is not a number") from None
        if not math.isfinite(out[k]):
            raise LogError(path, f"{name} (row {k + row0})", text, "must be a finite number (NaN and inf are "
                           "not allowed: fill or cut the gap in the log)")
    return out


def read_log(path, n: int, columns: dict[str, str] | None = None, units: str = "rad") -> Log:
    """Read and check the log ``path`` of an n-joint rig (see the module docstring).

    Raises :class:`LogError` for a missing or malformed column, a non-finite entry, a
    time column that is not increasing and uniform (within :data:`TIME_JITTER`) or a log
    of fewer than :data:`MIN_SAMPLES` samples.
    """
    path = Path(path)
    if units not in UNITS:
        raise LogError("--units", "--units", units, f"must be one of {list(UNITS)}")
    columns = dict(columns or {})
    header, rows = _read_table(path)
    ours = ["time"] + [f"{s}[{i + 1}]" for s in ("u", "theta", "theta_m") for i in range(n)]
    for key in columns:
        if key not in ours + [f"i_a[{i + 1}]" for i in range(n)]:
            raise LogError("--columns", "--columns", key, f"is not a log column of an n = {n} rig (known: "
                           f"{', '.join(ours)}, i_a[i])")
    index = {h: j for j, h in enumerate(header)}

    def column(name: str, required: bool = True):
        theirs = columns.get(name, name)
        if theirs not in index:
            if not required:
                return None
            hint = f" (mapped from {name})" if theirs != name else ""
            raise LogError(path, "column " + theirs, None, f"missing{hint}: the log has {', '.join(header)}; "
                           "map other names with --columns OURS=THEIRS")
        return _numbers(path, theirs, [r[index[theirs]] for r in rows])

    t = column("time")
    if t.size < MIN_SAMPLES:
        raise LogError(path, "<rows>", t.size, f"too short: at least {MIN_SAMPLES} samples are needed to identify "
                       "from (a few periods of the slowest mode)")
    dt = np.diff(t)
    if not np.all(dt > 0):
        k = int(np.flatnonzero(~(dt > 0))[0])
        raise LogError(path, f"time (row {k + 3})", t[k + 1], f"must increase (previous {t[k]!r})")
    mean = (t[-1] - t[0]) / (t.size - 1)
    dev = np.abs(dt - mean)
    if dev.max() > TIME_JITTER * mean:
        k = int(np.argmax(dev))
        raise LogError(path, f"time (row {k + 3})", t[k + 1], f"non-uniform sampling: step {dt[k]:.6g} s against the "
                       f"mean {mean:.6g} s (tolerance {TIME_JITTER:.0e} of it); resample the log first")
    f = UNITS[units]
    get = lambda s, req=True: [column(f"{s}[{i + 1}]", req) for i in range(n)]  # noqa: E731
    u = np.column_stack(get("u"))
    theta = np.column_stack(get("theta")) * f
    theta_m = np.column_stack(get("theta_m")) * f
    ia = get("i_a", False)
    i_a = None if any(c is None for c in ia) else np.column_stack(ia)
    return Log(t, u, theta, theta_m, i_a, str(path))


def quantum_of(y: np.ndarray) -> float:
    """Resolution of a quantised signal (rad): the grid step its values lie on, 0 if they lie on none."""
    y = np.asarray(y, float)
    vals = np.unique(y)
    if vals.size < 10:
        return 0.0
    q = float(np.min(np.diff(vals)))
    if q <= 0:
        return 0.0
    k = y / q
    if np.max(np.abs(k - np.round(k))) > 1e-3:
        return 0.0
    return float(f"{q:.9g}")   # the grid step, without the rounding of the differences


def check_excitation(log: Log, u_max) -> None:
    """Refuse a log the model cannot be fitted on: saturated command, no excitation, angles that do not move.

    ``u_max`` (V, per joint) is the amplifier limit of the fixed (nominal) plant.
    """
    u_max = joint_vector(u_max, log.n)
    for i in range(log.n):
        u = log.u[:, i]
        share = float(np.mean(np.abs(u) >= u_max[i] * (1 - 1e-9)))
        if share > MAX_SATURATED:
            raise LogError(log.source, f"u[{i + 1}]", f"{share:.1%} of samples at |u| >= {u_max[i]:g} V",
                           f"saturated log: at most {MAX_SATURATED:.0%} of the samples may be at the amplifier "
                           "limit (eq. 4 clips them); lower the excitation amplitude")
        if np.std(u) < 1e-3 * u_max[i]:
            raise LogError(log.source, f"u[{i + 1}]", f"std {np.std(u):.3g} V", "unexcited log: the command does not "
                           f"vary (std below 1e-3 u_max = {1e-3 * u_max[i]:.3g} V); run an excitation (fjedr excite)")
        for name, y in (("theta", log.theta[:, i]), ("theta_m", log.theta_m[:, i])):
            q = quantum_of(y)
            spread = float(np.ptp(y))
            if spread == 0.0 or (q > 0 and spread < 20 * q):
                raise LogError(log.source, f"{name}[{i + 1}]", f"range {spread:.3g} rad", "unexcited log: the angle "
                               "moves by fewer than 20 sensor counts; raise the excitation amplitude")
