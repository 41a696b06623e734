"""Your own law on the Rust plant: LQR regulation of the robot at a pose.

The plant (2.2) is linearised at rest at the pose with python-control (``interop.to_iosys`` and
``control.linearize``), an LQR gain is designed on it (``control.lqr``), and the linear
state feedback ``u = -K (x - x_eq)`` runs as a ``PythonController`` on the nonlinear Rust plant,
continuously and then sampled at 100 Hz with noisy encoders and force limits.

Run:  python examples/lqr_pose.py            (needs the extras interop and plot for the figure)
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence

import numpy as np

import ppr_rs
from ppr_rs import interop


def lqr_controller(
    params: ppr_rs.RobotParams, pose: tuple[float, float, float]
) -> ppr_rs.PythonController:
    """An LQR state feedback holding ``(xB, yB, theta)`` at ``pose`` with the arm at rest."""
    import control

    x_eq = np.array([pose[0], pose[1], pose[2], pose[2], 0.0, 0.0, 0.0, 0.0])
    lin = control.linearize(interop.to_iosys(params), x_eq, np.zeros(3))
    q_weights = np.diag([10.0, 10.0, 5.0, 5.0, 1.0, 1.0, 1.0, 1.0])
    gain, _, _ = control.lqr(lin.A, lin.B, q_weights, np.eye(3))
    gain = np.asarray(gain)

    def law(t: float, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        return -gain @ (np.concatenate([q, qdot]) - x_eq)

    plan = ppr_rs.plan.rest_to_rest(
        start=(pose[0], pose[1], pose[2]), goal=(pose[0], pose[1], pose[2])
    )
    return ppr_rs.PythonController(params, law, traj=plan)


def main(argv: Sequence[str] | None = None) -> int:
    """Run both cases and print their outcome; with a path argument, also save the figure."""
    args = list(sys.argv[1:] if argv is None else argv)
    params = ppr_rs.RobotParams()
    ctrl = lqr_controller(params, (1.0, 1.0, math.pi / 4))
    x0 = (0.4, 0.4, 0.6, 0.6, 0.0, 0.0, 0.0, 0.0)  # the paper's initial deviation
    runs = {
        "continuous": ppr_rs.simulate(ctrl, x0=x0, t_final=20.0),
        "100 Hz, encoders, |F| <= 2 N": ppr_rs.simulate(
            ctrl,
            x0=x0,
            t_final=20.0,
            control_rate=100.0,
            sensor=ppr_rs.Sensor(noise_q=(5e-4, 5e-4, 1e-3, 1e-3), noise_qdot=5e-3),
            actuator=ppr_rs.Actuator(limit=(2.0, 2.0, 1.0)),
            seed=1,
        ),
    }
    for name, res in runs.items():
        err = np.linalg.norm(res.flat_error[-1])
        print(
            f"{name:32s} status {res.status}, final flat-output error {err:.2e} m/rad, "
            f"peak |u| {np.max(np.abs(res.u)):.3f}"
        )
    if args:
        from ppr_rs import plotting

        fig = plotting.plot_comparison(runs, title="LQR at the pose (1, 1, pi/4)")
        plotting.savefig(fig, args[0])
        print(f"wrote {args[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
