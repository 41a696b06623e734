//! How a run ended and its metrics: the accumulator of the tracking and effort metrics, written
//! once over lanes ([`LaneAcc`]) and used for one run ([`MetricsAcc`], one lane) and for the
//! `N` runs of a lanes kernel alike.

use crate::real::Pack;

/// How a run ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Outcome {
    /// Reached `n_steps * dt`.
    Completed,
    /// The state at grid point `step` (time `t = step * dt`) was non-finite or out of bound, or
    /// the law gave a non-finite input there; grid points before it were all finite.
    Diverged {
        /// Index of the first bad state.
        step: u64,
        /// Its time [s].
        t: f64,
    },
    /// Stopped at grid point `step` because `Options::cancel` was raised.
    Cancelled {
        /// The grid point reached.
        step: u64,
    },
}

/// Final metrics of one run; NaN where undefined (diverged runs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Metrics {
    /// sqrt(mean |e|^2) over the grid.
    pub rms_error: f64,
    /// max |e|.
    pub max_error: f64,
    /// |e(t_final)|.
    pub final_error: f64,
    /// sqrt(trapezoid integral of |u|^2 dt).
    pub effort_l2: f64,
    /// max over t of max(|F1|, |F2|, |T|).
    pub effort_peak: f64,
    /// max |theta2 - theta|.
    pub max_deflection: f64,
    /// The run diverged.
    pub diverged: bool,
    /// Time of divergence, NaN when none.
    pub t_diverged: f64,
    /// Time of the grid point after the last one with |theta2 - theta2*| > settle band: 0 when
    /// never outside, +inf when outside at t_final.
    pub t_settle_theta2: f64,
}

impl Metrics {
    /// Number of values in [`Metrics::to_array`].
    pub const COUNT: usize = 9;

    /// Every value NaN, not diverged: what a run that did not complete starts from.
    const UNDEFINED: Metrics = Metrics {
        rms_error: f64::NAN,
        max_error: f64::NAN,
        final_error: f64::NAN,
        effort_l2: f64::NAN,
        effort_peak: f64::NAN,
        max_deflection: f64::NAN,
        diverged: false,
        t_diverged: f64::NAN,
        t_settle_theta2: f64::NAN,
    };

    /// `[rms_error, max_error, final_error, effort_l2, effort_peak, max_deflection, diverged,
    /// t_diverged, t_settle_theta2]`.
    pub fn to_array(&self) -> [f64; Self::COUNT] {
        [
            self.rms_error,
            self.max_error,
            self.final_error,
            self.effort_l2,
            self.effort_peak,
            self.max_deflection,
            if self.diverged { 1.0 } else { 0.0 },
            self.t_diverged,
            self.t_settle_theta2,
        ]
    }
}

/// Tracking and effort metrics of `N` runs accumulated on the fly (definitions in
/// `ppr_rs.metrics`), on every grid point, in constant memory; one run is [`MetricsAcc`].
///
/// In lanes, every lane takes every point: a lane that has diverged keeps accumulating its
/// (parked) points, which changes nothing of its result (a diverged run's metrics are NaN, and
/// an overflow at or after the step of divergence does not move it). Each lane's operations are
/// the one run's, in the same order, so lanes and single runs agree bitwise.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LaneAcc<L, const N: usize> {
    dt: f64,
    band: f64,
    n: u64,
    sum_e2: L,
    max_e: L,
    last_e: L,
    effort_int: L,
    last_u2: L,
    peak_u: L,
    max_phi: L,
    /// One past the index of the last point with |theta2 - theta2*| > band (0: none), as a
    /// float (exact below 2^53).
    out_end: L,
    /// First grid point at which a sum overflowed (each point's |e|^2 and |u|^2 are finite,
    /// but their sums can still overflow); such a run counts as diverged there. `u64::MAX`
    /// when none did.
    overflow_at: [u64; N],
}

/// What [`LaneAcc::push_lanes`] takes of one grid point, on every lane.
#[derive(Clone, Copy, Debug)]
pub struct LaneInput<L> {
    /// |e|^2.
    pub e2: L,
    /// theta2 - theta2*.
    pub e_theta2: L,
    /// Inputs (F1, F2, T).
    pub u: [L; 3],
    /// |u|^2.
    pub u2: L,
    /// Deflection theta2 - theta.
    pub phi: L,
}

/// Lane-wise `f(a, b)`.
#[inline(always)]
fn zip<L: Pack<N>, const N: usize>(a: &L, b: &L, f: impl Fn(f64, f64) -> f64) -> L {
    let (a, b) = (a.lanes(), b.lanes());
    L::from_fn(|i| f(a[i], b[i]))
}

/// Lane-wise `f(a)`.
#[inline(always)]
fn map<L: Pack<N>, const N: usize>(a: &L, f: impl Fn(f64) -> f64) -> L {
    let a = a.lanes();
    L::from_fn(|i| f(a[i]))
}

impl<L: Pack<N>, const N: usize> LaneAcc<L, N> {
    /// Accumulators for grid spacing `dt` and settling band `band` [rad] (validated by
    /// `Options::with_settle_band`).
    pub fn new(dt: f64, band: f64) -> Self {
        let zero = L::splat(0.0);
        LaneAcc {
            dt,
            band,
            n: 0,
            sum_e2: zero,
            max_e: zero,
            last_e: zero,
            effort_int: zero,
            last_u2: zero,
            peak_u: zero,
            max_phi: zero,
            out_end: zero,
            overflow_at: [u64::MAX; N],
        }
    }

    /// Add one grid point on every lane.
    #[inline(always)]
    pub fn push_lanes(&mut self, p: &LaneInput<L>) {
        let en = map(&p.e2, f64::sqrt);
        if self.n > 0 {
            self.effort_int = self.effort_int + L::splat(0.5 * self.dt) * (self.last_u2 + p.u2);
        }
        self.sum_e2 = self.sum_e2 + p.e2;
        self.max_e = zip(&self.max_e, &en, f64::max);
        self.last_e = en;
        self.last_u2 = p.u2;
        let peak = zip(&self.peak_u, &p.u[0], |a, b| a.max(b.abs()));
        let peak = zip(&peak, &p.u[1], |a, b| a.max(b.abs()));
        self.peak_u = zip(&peak, &p.u[2], |a, b| a.max(b.abs()));
        self.max_phi = zip(&self.max_phi, &p.phi, |a, b| a.max(b.abs()));
        let (band, next) = (self.band, (self.n + 1) as f64);
        self.out_end = zip(&self.out_end, &p.e_theta2, |o, e| {
            if e.abs() > band {
                next
            } else {
                o
            }
        });
        let (s, f) = (self.sum_e2.lanes(), self.effort_int.lanes());
        if (0..N).any(|i| s[i].max(f[i]) > f64::MAX) {
            for i in 0..N {
                if s[i].max(f[i]) > f64::MAX && self.overflow_at[i] == u64::MAX {
                    self.overflow_at[i] = self.n;
                }
            }
        }
        self.n += 1;
    }

    /// The metrics of lane `i`, whose run ended with `outcome`.
    pub fn finish_lane(&self, i: usize, outcome: Outcome) -> Metrics {
        let lane = |v: &L| v.lanes()[i];
        let out_end = lane(&self.out_end) as u64;
        let overflowed = |step: u64| Outcome::Diverged {
            step,
            t: step as f64 * self.dt,
        };
        let k = self.overflow_at[i];
        let outcome = match outcome {
            Outcome::Completed if k != u64::MAX => overflowed(k),
            Outcome::Diverged { step, .. } if k < step => overflowed(k),
            o => o,
        };
        match outcome {
            Outcome::Completed => Metrics {
                rms_error: (lane(&self.sum_e2) / self.n as f64).sqrt(),
                max_error: lane(&self.max_e),
                final_error: lane(&self.last_e),
                effort_l2: lane(&self.effort_int).sqrt(),
                effort_peak: lane(&self.peak_u),
                max_deflection: lane(&self.max_phi),
                diverged: false,
                t_diverged: f64::NAN,
                t_settle_theta2: if out_end > 0 && out_end == self.n {
                    // Outside the band at t_final: not settled within the horizon.
                    f64::INFINITY
                } else {
                    out_end as f64 * self.dt
                },
            },
            // A run that did not complete has no metrics; a diverged one says when.
            Outcome::Cancelled { .. } => Metrics::UNDEFINED,
            Outcome::Diverged { t, .. } => Metrics {
                diverged: true,
                t_diverged: t,
                ..Metrics::UNDEFINED
            },
        }
    }
}

/// The metrics of one run.
pub type MetricsAcc = LaneAcc<f64, 1>;

impl MetricsAcc {
    /// Add the grid point with flat error `e`, inputs `u` and deflection `phi`.
    #[inline]
    pub fn push(&mut self, e: [f64; 3], u: [f64; 3], phi: f64) {
        let e2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2];
        let u2 = u[0] * u[0] + u[1] * u[1] + u[2] * u[2];
        self.push_squared(e2, e[2], u, u2, phi);
    }

    /// [`MetricsAcc::push`] with `e2 = |e|^2` and `u2 = |u|^2` already computed (in that
    /// order of operations); `e_theta2 = e[2]`.
    #[inline]
    pub fn push_squared(&mut self, e2: f64, e_theta2: f64, u: [f64; 3], u2: f64, phi: f64) {
        self.push_lanes(&LaneInput {
            e2,
            e_theta2,
            u,
            u2,
            phi,
        });
    }

    /// The metrics of a run that ended with `outcome`.
    pub fn finish(&self, outcome: Outcome) -> Metrics {
        self.finish_lane(0, outcome)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::real::{F4, F8};

    /// Lanes fed distinct points end bitwise where single-run accumulators fed the same do,
    /// through band crossings, signed zeros and an overflow in one lane.
    fn lanes_match_scalars<L: Pack<N>, const N: usize>() {
        let mut lanes = LaneAcc::<L, N>::new(1e-3, 0.01);
        let mut scalars = [MetricsAcc::new(1e-3, 0.01); N];
        for k in 0..300 {
            let v = |i: usize, c: f64| ((k * 7 + i * 13) as f64 * c).sin() * (1.0 + i as f64);
            let mut p = LaneInput {
                e2: L::from_fn(|i| v(i, 0.1).powi(2)),
                e_theta2: L::from_fn(|i| 0.02 * v(i, 0.05)),
                u: [
                    L::from_fn(|i| v(i, 0.3)),
                    L::from_fn(|i| -v(i, 0.2)),
                    L::from_fn(|i| if k % 9 == 0 { -0.0 } else { v(i, 0.7) }),
                ],
                u2: L::from_fn(|i| v(i, 0.4).powi(2)),
                phi: L::from_fn(|i| -0.1 * v(i, 0.9)),
            };
            if k == 200 || k == 201 {
                p.e2.lanes_mut()[1] = f64::MAX;
            }
            lanes.push_lanes(&p);
            for (i, acc) in scalars.iter_mut().enumerate() {
                let u = [p.u[0].lanes()[i], p.u[1].lanes()[i], p.u[2].lanes()[i]];
                acc.push_squared(
                    p.e2.lanes()[i],
                    p.e_theta2.lanes()[i],
                    u,
                    p.u2.lanes()[i],
                    p.phi.lanes()[i],
                );
            }
        }
        for (i, acc) in scalars.iter().enumerate() {
            for outcome in [Outcome::Completed, Outcome::Diverged { step: 250, t: 0.25 }] {
                let (a, b) = (lanes.finish_lane(i, outcome), acc.finish(outcome));
                let bits = |m: Metrics| m.to_array().map(f64::to_bits);
                assert_eq!(bits(a), bits(b), "lane {i} {outcome:?}");
            }
        }
        // Lane 1 overflowed at point 201: a completed run there counts as diverged.
        assert!(lanes.finish_lane(1, Outcome::Completed).diverged);
        assert!(!lanes.finish_lane(0, Outcome::Completed).diverged);
    }

    #[test]
    fn four_and_eight_lanes_match_scalar_accumulators_bitwise() {
        lanes_match_scalars::<F4, 4>();
        lanes_match_scalars::<F8, 8>();
    }
}
