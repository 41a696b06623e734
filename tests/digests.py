"""Digests of ``simulate`` and ``monte_carlo`` results on a fixed set of cases.

``python tests/digests.py`` records them into ``tests/data/digests.json`` together with a
fingerprint of the platform (machine, libc, the CPU's vector extensions, the kernels OpenBLAS
chose); ``test_digests.py`` checks that today's results have the same bits. Speed work must never
change a result: the digests were recorded before it and are re-recorded only for a deliberate
change of results. ``python tests/digests.py --case NAME`` prints one case's digest and this
process's OpenBLAS kernels as JSON (the test runs the plan's cases so under the recorded kernels).

The recorded fingerprint's ``blas_core`` was added after the recording: OpenBLAS picks its
kernels by CPU model, not only by the vector extensions, and on an AMD CPU with AVX-512 (whose
default kernels are OpenBLAS's ``Haswell``) the two ``plan.through`` cases reproduce the
recorded bits under its ``SkylakeX`` kernels (``OPENBLAS_CORETYPE=SkylakeX``; also under
``Cooperlake`` and ``SapphireRapids``, which share them for doubles) and not under ``Haswell``
or ``Zen``.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import platform
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import ppr_rs
from ppr_rs import plan
from ppr_rs.scenario import paper_scenario

PATH = Path(__file__).parent / "data" / "digests.json"


def fingerprint() -> dict[str, Any]:
    """What the bits may depend on besides the code."""
    flags: list[str] = []
    try:
        text = Path("/proc/cpuinfo").read_text()
        line = next(x for x in text.splitlines() if x.startswith("flags"))
        have = set(line.split(":", 1)[1].split())
        flags = sorted(f for f in ("avx2", "fma", "avx512f") if f in have)
    except (OSError, StopIteration):
        pass
    return {
        "machine": platform.machine(),
        "libc": list(platform.libc_ver()),
        "cpu_flags": flags,
        "numpy": np.__version__.split(".")[0],
        "blas_core": blas_core(),
    }


def blas_core() -> str | None:
    """The kernels OpenBLAS chose in this process for numpy's and scipy's linear algebra (its
    core name: ``"Haswell"``, ``"SkylakeX"``, ...; several joined by ``"/"`` if the libraries
    disagree), read from the loaded libraries; ``None`` where none is found."""
    import numpy.linalg  # noqa: F401  (loads numpy's OpenBLAS)

    try:
        import scipy.linalg  # noqa: F401  (loads scipy's)
    except ImportError:
        pass
    try:
        maps = Path("/proc/self/maps").read_text()
    except OSError:
        return None
    fields = (line.split(maxsplit=5) for line in maps.splitlines())
    paths = {f[5] for f in fields if len(f) == 6 and "openblas" in f[5]}
    names: set[str] = set()
    for path in sorted(paths):
        lib = ctypes.CDLL(path)
        for sym in (
            "openblas_get_corename",
            "scipy_openblas_get_corename",
            "scipy_openblas_get_corename64_",
        ):
            fn = getattr(lib, sym, None)
            if fn is not None:
                fn.restype = ctypes.c_char_p
                names.add(fn().decode())
                break
    return "/".join(sorted(names)) or None


# Cases whose plan is solved by numpy's and scipy's linear algebra (``plan.through``: a
# B-spline interpolation and a dense solve), whose BLAS/LAPACK kernels OpenBLAS chooses by the
# CPU model: their bits need the recorded CPU's vector extensions, AVX-512 included, and the
# recorded kernels (``blas_core``; a CPU with AVX-512F can be asked for them, which
# ``test_digests.py`` does in a child process). The other cases only
# need AVX2 and FMA besides the machine, libc and numpy: the core's one-trajectory loop runs its
# AVX2 build on both, and its eight-lane batch kernel (AVX-512F) gives bitwise the four-lane
# kernel's results (``tests/test_batch_kernels.py``).
LAPACK_CASES = frozenset({"pbc/through_matched", "flatness/through_matched"})


def needed(fp: dict[str, Any], name: str) -> dict[str, Any]:
    """What of the fingerprint ``fp`` the bits of case ``name`` depend on."""
    if name in LAPACK_CASES:
        return fp
    return without_blas({**fp, "cpu_flags": [f for f in fp["cpu_flags"] if f != "avx512f"]})


def without_blas(fp: dict[str, Any]) -> dict[str, Any]:
    """The fingerprint ``fp`` without OpenBLAS's choice of kernels."""
    return {k: v for k, v in fp.items() if k != "blas_core"}


def _digest(*arrays: Any) -> str:
    h = hashlib.sha256()
    for a in arrays:
        if a is None:
            h.update(b"none")
            continue
        arr = np.ascontiguousarray(np.asarray(a, dtype=np.float64))
        h.update(str(arr.shape).encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def _sim(res: ppr_rs.SimResult) -> str:
    return _digest(
        res.t,
        res.q,
        res.qdot,
        res.u,
        res.q_ref,
        res.extension,
        res.u_cmd,
        res.q_meas,
        res.qdot_meas,
    )


def _mc(mc: ppr_rs.MCResult) -> str:
    return _digest(*(np.asarray(mc.metrics[k], dtype=np.float64) for k in sorted(mc.metrics)))


def cases() -> dict[str, Callable[[], str]]:
    """The cases by name, each returning its digest."""
    ctrls = paper_scenario().build_controllers()
    pbc, flat = ctrls["pbc"], ctrls["flatness"]
    sensor = ppr_rs.Sensor(noise_q=(1e-3, 1e-3, 2e-3, 2e-3), resolution_q=(1e-4, 1e-4, 1e-3, 1e-3))
    act = ppr_rs.Actuator(limit=(0.5, 0.5, 0.2), time_constant=0.02)
    dist = ppr_rs.Disturbance(
        step=(0.05, 0.05, 0.0), step_time=15.0, sin_amp=(0.0, 0.0, 0.02), sin_freq=2.0
    )
    plant = ppr_rs.RobotParams(M=5.5, m=0.45, l=0.42, I=0.21, K=1.8)
    tour = plan.through([[0.5, 0.5, 0.8], [1.0, 0.7, 0.6], [1.5, 1.5, 0.8]], [5.0, 15.0, 25.0])
    out: dict[str, Callable[[], str]] = {}
    for name, c in (("pbc", pbc), ("flatness", flat)):
        out[f"{name}/paper"] = lambda c=c: _sim(ppr_rs.simulate(c))
        out[f"{name}/mismatch_disturbed"] = lambda c=c: _sim(
            ppr_rs.simulate(c, plant=plant, disturbance=dist)
        )
        out[f"{name}/through_matched"] = lambda c=c: _sim(
            ppr_rs.simulate(c.replace(traj=tour), x0="matched", t_final=30.0)
        )
        out[f"{name}/sampled_noise_delay_limits_lag"] = lambda c=c: _sim(
            ppr_rs.simulate(
                c,
                control_rate=200.0,
                control_delay=1,
                sensor=sensor,
                actuator=act,
                seed=3,
                noise_sample=5,
            )
        )
        out[f"{name}/mc_continuous"] = lambda c=c: _mc(
            ppr_rs.monte_carlo(
                c,
                n=24,
                seed=1,
                plant={"M": (4.0, 6.0), "K": (1.5, 2.5)},
                t_final=20.0,
                progress=False,
            )
        )
        out[f"{name}/mc_sampled"] = lambda c=c: _mc(
            ppr_rs.monte_carlo(
                c,
                n=12,
                seed=2,
                plant={"M": (4.0, 6.0)},
                t_final=20.0,
                control_rate=100.0,
                sensor=sensor,
                actuator=act,
                progress=False,
            )
        )
        gains = (
            {"kv": np.linspace([5.0, 5.0, 1.0], [20.0, 20.0, 4.0], 10)}
            if name == "pbc"
            else {"poles": -np.linspace(1.0, 3.0, 10)[:, None].repeat(4, axis=1)}
        )
        out[f"{name}/mc_gains"] = lambda c=c, g=gains: _mc(
            ppr_rs.monte_carlo(c, n=10, seed=3, t_final=20.0, gains=g, progress=False)
        )
    return out


def main() -> int:
    if sys.argv[1:2] == ["--case"]:
        name = sys.argv[2]
        print(json.dumps({"blas_core": blas_core(), "digest": cases()[name]()}))
        return 0
    data = {"fingerprint": fingerprint(), "digests": {k: f() for k, f in cases().items()}}
    PATH.write_text(json.dumps(data, indent=1) + "\n")
    print(f"wrote {len(data['digests'])} digests to {PATH}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
