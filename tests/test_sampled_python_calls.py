"""A ``PythonController`` in sampled-data mode costs one call of its law per control sample:
the core calls it at the sampling instants ``t_k = k / f`` and nowhere else."""

from __future__ import annotations

import numpy as np
import pytest

import ppr_rs


@pytest.mark.parametrize(("rate", "delay"), [(1000.0, 0), (100.0, 1), (20.0, 2)])
def test_the_law_is_called_once_per_sample(rate: float, delay: int) -> None:
    times: list[float] = []

    def law(t: float, q: np.ndarray, qdot: np.ndarray) -> tuple[float, float, float]:
        times.append(t)
        return (0.01, -0.01, 0.0)

    ctrl = ppr_rs.PythonController(ppr_rs.RobotParams(), law)
    res = ppr_rs.simulate(
        ctrl,
        t_final=0.5,
        control_rate=rate,
        control_delay=delay,
        sensor=ppr_rs.Sensor(noise_q=1e-3),
        actuator=ppr_rs.Actuator(limit=1.0, time_constant=0.01),
    )
    n_samples = round(0.5 * rate) + 1
    per = round(1000 / rate)
    assert len(times) == n_samples
    # At the grid points k dt, k = 0, per, 2 per, ... (dt = 1 ms).
    assert np.array_equal(np.asarray(times), (np.arange(n_samples) * per) * 1e-3)
    # Every step was integrated and recorded, the command held between the samples.
    assert res.t.shape == (501,)
    held = res.u_cmd[delay * per :]
    assert np.array_equal(held, np.tile([0.01, -0.01, 0.0], (len(held), 1)))
    assert not res.u_cmd[: delay * per].any()
