"""Type stubs for the compiled core ``ppr_rs._core`` (Rust, pyo3)."""

from collections.abc import Callable
from typing import Any, final

import numpy as np
import numpy.typing as npt

_F = npt.NDArray[np.float64]

__all__ = [
    "MAX_RECORDS",
    "MAX_STEPS",
    "MAX_THREADS",
    "CoreController",
    "coriolis",
    "energy",
    "extension_inverse",
    "feedforward",
    "flat_from_state",
    "forward_dynamics",
    "mass_matrix",
    "pool_threads",
    "record_pool_bytes",
    "release_record_buffers",
    "stiffness_matrix",
    "theta_d",
    "trajectory_eval",
]

MAX_STEPS: int
MAX_RECORDS: int
MAX_THREADS: int

def mass_matrix(params_: _F, q: _F) -> _F: ...
def coriolis(params_: _F, q: _F, qdot: _F) -> _F: ...
def stiffness_matrix(params_: _F) -> _F: ...
def forward_dynamics(params_: _F, q: _F, qdot: _F, u: _F) -> _F: ...
def energy(params_: _F, q: _F, qdot: _F) -> float: ...
def theta_d(params_: _F, flat: _F) -> _F: ...
def flat_from_state(params_: _F, x: _F, ext: _F) -> _F: ...
def extension_inverse(params_: _F, flat: _F) -> _F: ...
def feedforward(params_: _F, derivs: _F) -> _F: ...
def pool_threads() -> int: ...
def record_pool_bytes() -> int: ...
def release_record_buffers() -> int: ...
def trajectory_eval(breaks: _F, coeffs: _F, start: _F, goal: _F, t: _F) -> _F: ...

@final
class CoreController:
    @staticmethod
    def pbc(
        params_: _F, breaks: _F, coeffs: _F, start: _F, goal: _F, lam: _F, kv: _F
    ) -> CoreController: ...
    @staticmethod
    def flatness(
        params_: _F, breaks: _F, coeffs: _F, start: _F, goal: _F, beta: _F, extension0: _F
    ) -> CoreController: ...
    @staticmethod
    def python(
        params_: _F,
        law: Callable[..., Any],
        breaks: _F | None = None,
        coeffs: _F | None = None,
        start: _F | None = None,
        goal: _F | None = None,
    ) -> CoreController: ...
    @property
    def state_dim(self) -> int: ...
    def control(self, t: float, z: _F) -> tuple[_F, _F, _F]: ...
    def pbc_full_law(self, t: float, q: _F, qdot: _F) -> tuple[_F, _F]: ...
    def rk4_step(
        self, plant: _F, t: float, z: _F, dt: float, disturbance: _F | None = None
    ) -> _F: ...
    def simulate(
        self,
        plant: _F,
        x0: _F,
        dt: float,
        n_steps: int,
        record_every: int,
        state_bound: float,
        disturbance: _F | None = None,
    ) -> dict[str, Any]: ...
    def simulate_sampled(
        self,
        plant: _F,
        x0: _F,
        dt: float,
        n_steps: int,
        record_every: int,
        state_bound: float,
        steps_per_period: int,
        rate: float,
        delay: int,
        hardware: _F,
        seed: int,
        sample: int = 0,
        disturbance: _F | None = None,
    ) -> dict[str, Any]: ...
    def batch(
        self,
        plants: _F,
        x0: _F,
        dt: float,
        n_steps: int,
        state_bound: float,
        threads: int,
        disturbance: _F | None = None,
        kernel: str = "lanes",
        hardware: _F | None = None,
        steps_per_period: int = 1,
        rate: float = 1.0,
        delay: int = 0,
        seed: int = 0,
        first_sample: int = 0,
        gains: _F | None = None,
        noise_index: npt.NDArray[np.uint64] | None = None,
        settle_band: float = 0.01,
    ) -> _F: ...
    def batch_record(
        self,
        plants: _F,
        x0: _F,
        dt: float,
        n_steps: int,
        state_bound: float,
        threads: int,
        record_every: int,
        disturbance: _F | None = None,
        hardware: _F | None = None,
        steps_per_period: int = 1,
        rate: float = 1.0,
        delay: int = 0,
        seed: int = 0,
        first_sample: int = 0,
        gains: _F | None = None,
        noise_index: npt.NDArray[np.uint64] | None = None,
        settle_band: float = 0.01,
    ) -> dict[str, _F]: ...
