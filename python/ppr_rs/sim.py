"""``ppr_rs.simulate``: the closed loop integrated by the Rust core (module ``ppr_rs.sim``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from . import _core
from ._checks import check_bool, check_instance
from ._sampled import sampled_config
from ._validate import PAPER_X0, STATE_BOUND, sim_config
from .control import FlatnessController, PassivityController
from .disturbance import Disturbance
from .hardware import Actuator, Sensor
from .law import PythonController
from .result import SimResult, SimulationDiverged

__all__ = ["core_array", "core_controller", "simulate"]


def core_array(a: Any) -> np.ndarray[Any, np.dtype[np.float64]]:
    """``a`` as the core takes arrays: aligned, C-contiguous float64 (a copy only when needed;
    arrays deserialised from out-of-band buffers, as Dask sends them, can be unaligned)."""
    return np.require(a, dtype=np.float64, requirements=["C", "A"])


Controller = PassivityController | FlatnessController | PythonController


def core_controller(controller: Controller) -> Any:
    """The compiled controller for ``controller``, built once and kept on it.

    Controllers are immutable, so the compiled form can never go stale: it is stored once as
    ``_core_cache`` (bypassing the frozen ``__setattr__``) and dropped on pickling. A
    ``PythonController`` is compiled per call (its law is a live Python object).
    """
    cached = controller.__dict__.get("_core_cache")
    if cached is not None:
        return cached
    if isinstance(controller, PythonController):
        # Built per call: the law is a live Python object (never cached, never pickled).
        tr_py = controller.traj
        plan = (
            ()
            if tr_py is None
            else tuple(core_array(a) for a in (tr_py.breaks, tr_py.coeffs, tr_py.start, tr_py.goal))
        )
        return _core.CoreController.python(
            core_array(controller.params.as_array()), controller.law, *plan
        )
    tr = controller.traj
    args = (
        core_array(controller.params.as_array()),
        core_array(tr.breaks),
        core_array(tr.coeffs),
        core_array(tr.start),
        core_array(tr.goal),
    )
    if isinstance(controller, PassivityController):
        gains = (core_array(controller.lam), core_array(controller.kv))
        core = _core.CoreController.pbc(*args, *gains)
    elif isinstance(controller, FlatnessController):
        core = _core.CoreController.flatness(
            *args, core_array(controller.beta), core_array(controller.extension0)
        )
    else:  # pragma: no cover - guarded by callers
        raise TypeError(
            "controller must be a PassivityController or FlatnessController, "
            f"got {type(controller).__name__}"
        )
    object.__setattr__(controller, "_core_cache", core)
    return core


def check_controller(controller: Any) -> None:
    """Raise ``TypeError`` unless ``controller`` is one of the package's controllers."""
    check_instance(
        "controller",
        controller,
        (PassivityController, FlatnessController, PythonController),
        "a PassivityController, FlatnessController or PythonController",
    )


def check_disturbance(disturbance: Any) -> Disturbance | None:
    """Normalise the ``disturbance`` argument."""
    if disturbance is None:
        return None
    dist: Disturbance = check_instance(
        "disturbance", disturbance, Disturbance, "a ppr_rs.Disturbance or None"
    )
    return dist


def simulate(
    controller: Controller,
    x0: Any = PAPER_X0,
    t_final: float = 40.0,
    dt: float = 1e-3,
    plant: Any = None,
    record_every: int = 1,
    *,
    strict: bool = False,
    state_bound: float = STATE_BOUND,
    disturbance: Disturbance | None = None,
    control_rate: float | None = None,
    control_delay: int = 0,
    sensor: Sensor | None = None,
    actuator: Actuator | None = None,
    seed: int = 0,
    noise_sample: int = 0,
) -> SimResult:
    """Simulate the closed loop with fixed-step classical RK4 (control law at every stage, or
    once per control period with ``control_rate``).

    Parameters
    ----------
    controller : PassivityController or FlatnessController
        The control law, with its own model parameters and plan.
    x0 : sequence of 8 floats, mapping or "matched"
        Initial ``[xB, yB, theta, theta2, xB_dot, yB_dot, theta_dot, theta2_dot]`` (m, rad,
        m/s, rad/s). Default: the paper's ``(0.4, 0.4, 0.6, 0.6, 0, 0, 0, 0)``. A mapping from
        some of these names keeps the paper's values for the others; ``"matched"`` starts at
        rest on the controller's plan at ``t = 0`` (:func:`ppr_rs.flatness.matched_state` on
        the controller's params), from where the model tracks the plan exactly.
    t_final : float
        Horizon [s], > 0. The run takes ``ceil(t_final / dt)`` steps (exact multiples are not
        rounded up).
    dt : float
        RK4 step [s], > 0 and <= ``t_final``.
    plant : RobotParams, optional
        Plant parameters when they differ from the controller's (model mismatch).
    record_every : int
        Keep every ``record_every``-th step: ``t[i] = i * dt * record_every``; at most the
        number of steps.
    strict : bool
        Raise ``SimulationDiverged`` (carrying the partial result) instead of returning a
        result with ``status == "diverged"``.
    state_bound : float
        The run diverges when any state entry (extension included) exceeds this magnitude, or
        when a state entry, an input or the reference becomes non-finite (whatever the bound,
        ``inf`` included). Default 1e6.
    disturbance : Disturbance, optional
        Additive input disturbance at the plant.
    control_rate : float, optional
        Sampled-data control at this rate [Hz]: the law reads the measured state at
        ``t_k = k / control_rate`` and its command is held (zero-order hold); ``1 / (rate dt)``
        must be a whole number. None (default): the continuous closed loop, unchanged.
        Semantics: ``docs/sampled_data.md``.
    control_delay : int
        Whole periods between a sample and its command acting (zero before the first arrives).
    sensor : Sensor, optional
        Noise, quantisation and differenced rates of the measurement (needs ``control_rate``).
    actuator : Actuator, optional
        Saturation and first-order lag of the inputs (needs ``control_rate``).
    seed : int
        Seed of the sensor noise (0 .. 2**64 - 1): the same seed gives the same result.
    noise_sample : int
        Which noise stream of ``seed`` the sensor draws from (0 .. 2**64 - 1): the stream of
        Monte-Carlo sample ``noise_sample``, so that ``simulate(**mc.sample_kwargs(i))`` is
        sample ``i`` of ``monte_carlo`` bit for bit. Default 0; needs ``control_rate`` when
        not 0.

    Returns
    -------
    SimResult
        Arrays ``t (n,)``, ``q (n, 4)``, ``qdot (n, 4)``, ``u (n, 3)``, ``q_ref (n, 4)``; a
        diverged run keeps the finite prefix of every array.

    Raises
    ------
    TypeError, ValueError
        A bad argument (the message names it); nothing has run.
    SimulationDiverged
        With ``strict=True``, when the run diverges.
    """
    check_controller(controller)
    cfg = sim_config(
        controller.params, x0, t_final, dt, plant, record_every, state_bound, traj=controller.traj
    )
    dist = check_disturbance(disturbance)
    strict = check_bool("strict", strict)
    sc = sampled_config(cfg.dt, control_rate, control_delay, sensor, actuator, seed)
    stream = check_noise_sample(noise_sample)
    if sc is None and stream:
        raise ValueError("noise_sample needs a control_rate (it selects a sensor noise stream)")
    core = core_controller(controller)
    common = (
        core_array(cfg.plant.as_array()),
        cfg.x0,
        cfg.dt,
        cfg.n_steps,
        cfg.record_every,
        cfg.state_bound,
    )
    d_arr = None if dist is None else dist.as_array()
    meta: dict[str, Any] = {
        "controller": controller.kind,
        "plant": cfg.plant,
        "t_final": cfg.t_final,
    }
    if dist is not None:
        meta["disturbance"] = dist
    try:
        if sc is None:
            out = core.simulate(*common, d_arr)
        else:
            meta["control_rate"] = sc.control_rate
            hw = np.concatenate([sc.sensor.as_array(), sc.actuator.as_array()])
            out = core.simulate_sampled(
                *common,
                sc.steps_per_period,
                sc.control_rate,
                sc.delay,
                hw,
                sc.seed,
                stream,
                d_arr,
            )
    except Exception as exc:
        partial = getattr(exc, "partial", None)
        if isinstance(partial, dict):  # a Python law failed: attach what ran before
            exc.result = finish(partial, cfg.dt, cfg.record_every, False, meta)  # type: ignore[attr-defined]
            del exc.partial  # type: ignore[attr-defined]
        raise
    # The continuous loop keeps finite points only (state, inputs and reference, each checked
    # before it is recorded): its arrays need no second look. The sampled loop's also hold the
    # measurements, which the core vouches for in ``records_finite``.
    checked = sc is None or out.get("records_finite") is True
    return finish(out, cfg.dt, cfg.record_every, strict, meta, checked=checked)


def check_noise_sample(noise_sample: Any) -> int:
    """``noise_sample`` as a noise stream index in ``0 .. 2**64 - 1``, or raise naming it."""
    if isinstance(noise_sample, (bool, np.bool_)) or not isinstance(
        noise_sample, (int, np.integer)
    ):
        raise TypeError(f"noise_sample must be an int, got {type(noise_sample).__name__}")
    v = int(noise_sample)
    if not 0 <= v < 2**64:
        raise ValueError(f"noise_sample must be in 0 .. 2**64 - 1, got {v}")
    return v


def _first_non_finite(arrays: list[Any]) -> int | None:
    """Index of the first record holding a non-finite value in any of ``arrays``, or None."""
    n = len(arrays[0])
    if n == 0:
        return None
    # The core keeps finite points only, so the whole-array check (one fast reduction per
    # array) nearly always settles it; the row-by-row search runs only when it fails.
    if all(bool(np.isfinite(a).all()) for a in arrays):
        return None
    bad = np.zeros(n, dtype=bool)
    for a in arrays:
        bad |= ~np.isfinite(np.asarray(a, dtype=np.float64).reshape(n, -1)).all(axis=1)
    return int(np.argmax(bad)) if bad.any() else None


def finish(
    out: dict[str, Any],
    dt: float,
    record_every: int,
    strict: bool,
    meta: dict[str, Any],
    *,
    checked: bool = False,
) -> SimResult:
    """Build the ``SimResult`` from the core's arrays (no copies) and apply ``strict``.

    Non-finite always means diverged: a record holding a non-finite value (state, input or
    reference) ends the kept prefix there, whatever the core's bound check said. With
    ``checked``, the core has already guaranteed every record finite and the arrays are not
    scanned again.
    """
    names = ["t", "q", "qdot", "u", "q_ref"] + [
        name for name in ("extension", "u_cmd", "q_meas", "qdot_meas") if out.get(name) is not None
    ]
    arrays = {name: out[name] for name in names}
    status = str(out["status"])
    t_div = None if out.get("t_diverged") is None else float(out["t_diverged"])
    cut = None if checked else _first_non_finite(list(arrays.values()))
    if cut is not None:
        t_cut = float(out["t"][cut])
        arrays = {name: a[:cut] for name, a in arrays.items()}
        status, t_div = "diverged", t_cut if t_div is None else min(t_div, t_cut)
    n = len(arrays["t"])
    msg = (
        "reached t_final"
        if status == "ok"
        else f"diverged at t = {t_div:.6g} s: the state, the input or the reference became "
        f"non-finite or the state left the bound; {n} finite sample(s) kept"
    )
    res = SimResult(
        t=arrays["t"],
        q=arrays["q"],
        qdot=arrays["qdot"],
        u=arrays["u"],
        q_ref=arrays["q_ref"],
        status=status,
        t_diverged=t_div,
        extension=arrays.get("extension"),
        message=msg,
        dt=dt,
        record_every=record_every,
        meta=meta,
        u_cmd=arrays.get("u_cmd"),  # type: ignore[arg-type]
        q_meas=arrays.get("q_meas"),  # type: ignore[arg-type]
        qdot_meas=arrays.get("qdot_meas"),  # type: ignore[arg-type]
    )
    if strict and status != "ok":
        raise SimulationDiverged(msg, res)
    return res
