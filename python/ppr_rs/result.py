"""The result of a closed-loop simulation."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import zipfile
import zlib
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from ._checks import check_instance
from ._io import atomic_file

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["COLUMN_UNITS", "SimResult", "SimulationDiverged"]

FloatArray = npt.NDArray[np.float64]

#: Columns of ``SimResult.to_dataframe()`` and their units (the index is ``t`` [s]).
COLUMN_UNITS: dict[str, str] = {
    "xB": "m",
    "yB": "m",
    "theta": "rad",
    "theta2": "rad",
    "xB_dot": "m/s",
    "yB_dot": "m/s",
    "theta_dot": "rad/s",
    "theta2_dot": "rad/s",
    "F1": "N",
    "F2": "N",
    "T": "N·m",
    "xB_ref": "m",
    "yB_ref": "m",
    "theta_ref": "rad",
    "theta2_ref": "rad",
    "phi": "rad",
    "ext_F1": "N",
    "ext_F1_dot": "N/s",
    "ext_F2": "N",
    "ext_F2_dot": "N/s",
}

#: Format tag written into ``SimResult.save`` files.
NPZ_FORMAT = "ppr_rs.SimResult/1"
_ARRAYS = ("t", "q", "qdot", "u", "q_ref")
#: The sampled-data arrays and the array each one is in continuous mode.
_MEASURED = {"u_cmd": "u", "q_meas": "q", "qdot_meas": "qdot"}


@dataclasses.dataclass(eq=False)
class SimResult:
    """Recorded closed-loop trajectory.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Time [s], ``t[i] = i * dt * record_every``.
    q : ndarray, shape (n, 4)
        ``xB [m], yB [m], theta [rad], theta2 [rad]``.
    qdot : ndarray, shape (n, 4)
        Their rates.
    u : ndarray, shape (n, 3)
        ``F1 [N], F2 [N], T [N·m]``: the input the plant receives at ``t[i]`` (after the delay,
        limit and lag of sampled-data control; without the disturbance).
    q_ref : ndarray, shape (n, 4)
        The controller's desired ``q`` at ``t[i]`` (``theta_d`` from the flatness map (4.2)).
    status : str
        ``"ok"`` or ``"diverged"``.
    t_diverged : float or None
        Time of the first RK4 step whose result was non-finite or left ``state_bound``.
    extension : ndarray, shape (n, 4) or None
        Flatness controller only: ``(F1, F1dot, F2, F2dot)`` of the dynamic extension.
    message : str
        Human-readable detail on the status.
    dt, record_every : float, int
        Integration step [s] and recording decimation.
    u_cmd : ndarray, shape (n, 3)
        The controller's command in force at ``t[i]`` (sampled-data control: after the delay,
        before the actuator); ``u`` itself in continuous mode.
    q_meas, qdot_meas : ndarray, shape (n, 4)
        The measurement that command was computed from (noise, quantisation, differenced
        rates); ``q`` and ``qdot`` themselves in continuous mode.
    """

    t: FloatArray
    q: FloatArray
    qdot: FloatArray
    u: FloatArray
    q_ref: FloatArray
    status: str = "ok"
    t_diverged: float | None = None
    extension: FloatArray | None = None
    message: str = ""
    dt: float = float("nan")
    record_every: int = 1
    meta: dict[str, Any] = dataclasses.field(default_factory=dict)
    u_cmd: FloatArray = None  # type: ignore[assignment]  # None: the same array as u
    q_meas: FloatArray = None  # type: ignore[assignment]  # None: the same array as q
    qdot_meas: FloatArray = None  # type: ignore[assignment]  # None: the same array as qdot

    def __post_init__(self) -> None:
        for name, same in _MEASURED.items():
            if getattr(self, name) is None:
                setattr(self, name, getattr(self, same))

    @property
    def sampled(self) -> bool:
        """Whether the command or the measurement differ from ``u`` / ``(q, qdot)`` arrays
        (a sampled-data run); False in continuous mode."""
        return any(
            getattr(self, name) is not getattr(self, same) for name, same in _MEASURED.items()
        )

    @property
    def ok(self) -> bool:
        """True when the run reached ``t_final``."""
        return self.status == "ok"

    @property
    def x(self) -> FloatArray:
        """Full state ``[q, qdot]``, shape (n, 8)."""
        return np.hstack([self.q, self.qdot])

    @property
    def phi(self) -> FloatArray:
        """Arm deflection ``theta2 - theta`` [rad], shape (n,)."""
        return self.q[:, 3] - self.q[:, 2]

    @property
    def flat_error(self) -> FloatArray:
        """Flat-output error ``(xB - xB*, yB - yB*, theta2 - theta2*)``, shape (n, 3)."""
        return self.q[:, [0, 1, 3]] - self.q_ref[:, [0, 1, 3]]

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def __repr__(self) -> str:
        tail = f", t_diverged={self.t_diverged}" if self.t_diverged is not None else ""
        t_end = self.t[-1] if len(self) else None
        return f"SimResult(n={len(self)}, t_end={t_end}, status={self.status!r}{tail})"

    def __eq__(self, other: object) -> bool:
        """Field-by-field equality: arrays bitwise equal (NaN equals NaN), ``meta`` deeply equal."""
        if not isinstance(other, SimResult):
            return NotImplemented
        return all(
            _deep_equal(getattr(self, f.name), getattr(other, f.name))
            for f in dataclasses.fields(self)
        )

    __hash__ = None  # type: ignore[assignment]  # mutable, compared by value

    # ------------------------------------------------------------------ tabular view
    def to_dataframe(self, *, units: bool = False) -> pd.DataFrame:
        """The recorded samples as a ``pandas.DataFrame`` (needs the ``dataframe`` extra).

        Parameters
        ----------
        units : bool
            Append the unit to every column name (``"xB [m]"``, index ``"t [s]"``); by default
            the names are bare and the units are in ``df.attrs["units"]``.

        Returns
        -------
        pandas.DataFrame
            One row per sample, indexed by time ``t`` [s]. Columns (``COLUMN_UNITS``):
            ``xB, yB, theta, theta2`` (``q``), ``xB_dot ... theta2_dot`` (``qdot``),
            ``F1, F2, T`` (``u``), ``xB_ref ... theta2_ref`` (``q_ref``), ``phi`` and, for the
            flatness controller, ``ext_F1, ext_F1_dot, ext_F2, ext_F2_dot``.
        """
        try:
            import pandas as pd
        except ImportError as exc:  # pragma: no cover - exercised only without pandas
            raise ImportError(
                "SimResult.to_dataframe needs pandas: pip install 'ppr_rs[dataframe]'"
            ) from exc
        names = list(COLUMN_UNITS)
        blocks = [self.q, self.qdot, self.u, self.q_ref, self.phi[:, None]]
        if self.extension is not None:
            blocks.append(self.extension)
        else:
            names = names[:-4]
        data = np.hstack([np.asarray(b, dtype=np.float64).reshape(len(self), -1) for b in blocks])
        cols = [f"{n} [{COLUMN_UNITS[n]}]" for n in names] if units else names
        index = pd.Index(np.asarray(self.t, dtype=np.float64), name="t [s]" if units else "t")
        df = pd.DataFrame(data, index=index, columns=cols)
        df.attrs["units"] = {"t": "s", **{n: COLUMN_UNITS[n] for n in names}}
        df.attrs["status"] = self.status
        return df

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the result to a ``.npz`` file (arrays plus a JSON header).

        The arrays ``t, q, qdot, u, q_ref`` (and ``extension``) are stored as they are; the
        status, message, ``dt``, ``record_every`` and ``meta`` (the scenario, when the run came
        from one) go into a JSON document stored in the same file. ``meta`` may hold numbers,
        strings, booleans, None, lists, tuples, dicts with string keys, numpy arrays,
        ``RobotParams`` and ``Disturbance``.

        Parameters
        ----------
        path : str or path-like
            Target file; ``.npz`` is appended when missing.

        Returns
        -------
        Path
            The file written.

        Raises
        ------
        TypeError
            ``path`` is not a file name, or ``meta`` holds a value that cannot be stored (the
            message names its key).

        Notes
        -----
        The file is written to a temporary file in the same directory and renamed over
        ``path`` when complete: a write that fails part-way (a full disk, a signal) leaves the
        previous file as it was and no temporary file behind.
        """
        target = Path(check_instance("path", path, (str, os.PathLike), "a file name"))
        if target.suffix != ".npz":
            target = target.with_name(target.name + ".npz")
        header = {
            "format": NPZ_FORMAT,
            "status": self.status,
            "t_diverged": self.t_diverged,
            "message": self.message,
            "dt": self.dt,
            "record_every": self.record_every,
            "has_extension": self.extension is not None,
            "sampled": self.sampled,
            "meta": self.meta,
        }
        text = json.dumps(_encode(header, "result"), allow_nan=False)
        arrays: dict[str, Any] = {name: np.asarray(getattr(self, name)) for name in _ARRAYS}
        if self.extension is not None:
            arrays["extension"] = np.asarray(self.extension)
        if self.sampled:
            arrays.update({name: np.asarray(getattr(self, name)) for name in _MEASURED})
        with atomic_file(target) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, header=np.array(text), **arrays)
        return target

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> SimResult:
        """Read a result written by :meth:`save`; the result compares equal to the saved one.

        Raises
        ------
        TypeError
            ``path`` is not a file name.
        OSError
            The file cannot be opened (missing, a directory, no permission).
        ValueError
            The file is not a ``SimResult`` archive (truncated, corrupted, another kind of file)
            or its content is inconsistent (shapes, dtypes, status, non-finite values in a run
            labelled ok, times that do not match ``dt * record_every``); the message names the
            file and the problem.
        """
        p = Path(check_instance("path", path, (str, os.PathLike), "a file name"))
        try:
            data = np.load(p, allow_pickle=False)
            if not isinstance(data, np.lib.npyio.NpzFile):
                raise _BadFile("a single .npy array, not an .npz archive")
            with data:
                return _from_archive(cls, data)
        except _BadFile as exc:
            raise ValueError(f"{p}: not a ppr_rs SimResult file: {exc}") from None
        except (FileNotFoundError, IsADirectoryError, PermissionError):
            raise
        except (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
            raise ValueError(
                f"{p}: not a ppr_rs SimResult file (truncated, corrupted or another "
                f"kind of file): {type(exc).__name__}: {exc}"
            ) from None


class _BadFile(Exception):
    """A ``SimResult`` file whose content is inconsistent (the message says how)."""


_SHAPES: dict[str, tuple[int, ...]] = {
    "t": (),
    "q": (4,),
    "qdot": (4,),
    "u": (3,),
    "q_ref": (4,),
    "extension": (4,),
    "u_cmd": (3,),
    "q_meas": (4,),
    "qdot_meas": (4,),
}


def _from_archive(cls: type[SimResult], data: Any) -> SimResult:
    """Check and decode an open ``.npz`` archive (raises ``_BadFile``)."""
    files = set(data.files)
    if "header" not in files:
        raise _BadFile("no header (an .npz file not written by SimResult.save)")
    raw = data["header"]
    if raw.shape != () or raw.dtype.kind != "U":
        raise _BadFile(f"the header is not a text (dtype {raw.dtype}, shape {raw.shape})")
    try:
        header = _decode(json.loads(str(raw[()])))
    except (ValueError, TypeError, KeyError) as exc:
        raise _BadFile(f"the header is not valid: {exc}") from None
    if not isinstance(header, dict) or header.get("format") != NPZ_FORMAT:
        fmt = header.get("format") if isinstance(header, dict) else None
        raise _BadFile(f"unsupported format {fmt!r} (expected {NPZ_FORMAT!r})")
    status = header.get("status")
    if status not in ("ok", "diverged"):
        raise _BadFile(f"unknown status {status!r} (expected 'ok' or 'diverged')")
    t_div: Any = header.get("t_diverged")
    if status == "ok" and t_div is not None:
        raise _BadFile(f"status 'ok' with t_diverged = {t_div!r}")
    if status == "diverged" and not (
        _is_real(t_div) and math.isfinite(float(t_div)) and float(t_div) >= 0
    ):
        raise _BadFile(f"status 'diverged' needs a time t_diverged >= 0, got {t_div!r}")
    dt: Any = header.get("dt")
    if not _is_real(dt):
        raise _BadFile(f"dt must be a number > 0, got {dt!r}")
    dt = float(dt)
    if not (math.isnan(dt) or (math.isfinite(dt) and dt > 0)):
        raise _BadFile(f"dt must be a number > 0, got {dt!r}")
    every = header.get("record_every")
    if not isinstance(every, int) or isinstance(every, bool) or every < 1:
        raise _BadFile(f"record_every must be an int >= 1, got {every!r}")
    has_ext = header.get("has_extension")
    if not isinstance(has_ext, bool):
        raise _BadFile(f"has_extension must be true or false, got {has_ext!r}")
    sampled = header.get("sampled", False)
    if not isinstance(sampled, bool):
        raise _BadFile(f"sampled must be true or false, got {sampled!r}")
    message, meta = header.get("message"), header.get("meta")
    if not isinstance(message, str) or not isinstance(meta, dict):
        raise _BadFile("the header's message must be a text and its meta a table")

    names = (
        list(_ARRAYS) + (["extension"] if has_ext else []) + (list(_MEASURED) if sampled else [])
    )
    missing = [n for n in names if n not in files]
    if missing:
        raise _BadFile(f"missing array(s) {missing}")
    arrays = {name: data[name] for name in names}
    n = arrays["t"].shape[0] if arrays["t"].ndim == 1 else -1
    for name, arr in arrays.items():
        want = (n, *_SHAPES[name])
        if arr.dtype != np.float64:
            raise _BadFile(f"array {name!r} has dtype {arr.dtype}, expected float64")
        if n < 0 or arr.shape != want:
            raise _BadFile(f"array {name!r} has shape {arr.shape}, expected {want}")
    for name, arr in arrays.items():
        if name == "q_ref" and np.all(np.isnan(arr)):
            continue  # no plan recorded (an open-loop run)
        if not np.all(np.isfinite(arr)):
            raise _BadFile(
                f"array {name!r} holds non-finite values in a run labelled {status!r} "
                "(a result keeps only finite samples)"
            )
    if not math.isnan(dt) and n > 0:
        expected = np.arange(n, dtype=np.float64) * dt * every
        if not np.allclose(arrays["t"], expected, rtol=1e-9, atol=0.0):
            raise _BadFile(f"t does not match t[i] = i * dt * record_every (dt = {dt}, {every})")
    return cls(
        t=arrays["t"],
        q=arrays["q"],
        qdot=arrays["qdot"],
        u=arrays["u"],
        q_ref=arrays["q_ref"],
        status=status,
        t_diverged=None if t_div is None else float(t_div),
        extension=arrays.get("extension"),
        message=message,
        dt=float(dt),
        record_every=every,
        meta=meta,
        u_cmd=arrays.get("u_cmd"),  # type: ignore[arg-type]
        q_meas=arrays.get("q_meas"),  # type: ignore[arg-type]
        qdot_meas=arrays.get("qdot_meas"),  # type: ignore[arg-type]
    )


def _is_real(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


class SimulationDiverged(RuntimeError):
    """Raised by ``simulate(..., strict=True)`` when the run diverges.

    ``.result`` keeps the finite prefix of the run.
    """

    def __init__(self, message: str, result: SimResult) -> None:
        super().__init__(message)
        self.result = result


# ---------------------------------------------------------------------- helpers
def _deep_equal(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        if not (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)):
            return False
        if a.shape != b.shape or a.dtype != b.dtype:
            return False
        if a.dtype.kind in "fc":
            return bool(np.array_equal(a, b, equal_nan=True))
        return bool(np.array_equal(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_deep_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return (
            type(a) is type(b)
            and len(a) == len(b)
            and all(_deep_equal(x, y) for x, y in zip(a, b, strict=True))
        )
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return bool(a == b)


def _encode(value: Any, key: str) -> Any:
    """JSON-ready form of ``value``; tags keep tuples, arrays, non-finite floats and params."""
    from .disturbance import Disturbance
    from .params import RobotParams

    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)) and not isinstance(value, np.bool_):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else {"__float__": repr(v)}
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "biuf":
            raise TypeError(f"{key}: cannot store a numpy array of dtype {value.dtype}")
        return {
            "__ndarray__": _encode(value.tolist(), key),
            "dtype": value.dtype.str,
            "shape": list(value.shape),
        }
    if isinstance(value, RobotParams):
        return {"__RobotParams__": dataclasses.asdict(value)}
    if isinstance(value, Disturbance):
        return {"__Disturbance__": {k: list(v) for k, v in dataclasses.asdict(value).items()}}
    if isinstance(value, tuple):
        return {"__tuple__": [_encode(v, f"{key}[{i}]") for i, v in enumerate(value)]}
    if isinstance(value, list):
        return [_encode(v, f"{key}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise TypeError(f"{key}: dict keys must be strings to be stored, got {k!r}")
            if k.startswith("__") and k.endswith("__"):
                raise TypeError(f"{key}: the key {k!r} is reserved")
            out[k] = _encode(v, f"{key}.{k}")
        return out
    raise TypeError(f"{key}: cannot store a value of type {type(value).__name__}")


def _decode(value: Any) -> Any:
    """Inverse of :func:`_encode`."""
    from .disturbance import Disturbance
    from .params import RobotParams

    if isinstance(value, list):
        return [_decode(v) for v in value]
    if not isinstance(value, dict):
        return value
    if "__float__" in value:
        return float(value["__float__"])
    if "__ndarray__" in value:
        arr = np.array(_decode(value["__ndarray__"]), dtype=np.dtype(value["dtype"]))
        return arr.reshape(value["shape"])
    if "__RobotParams__" in value:
        return RobotParams(**value["__RobotParams__"])
    if "__Disturbance__" in value:
        return Disturbance(**{k: tuple(v) for k, v in value["__Disturbance__"].items()})
    if "__tuple__" in value:
        return tuple(_decode(v) for v in value["__tuple__"])
    return {k: _decode(v) for k, v in value.items()}
