//! The run metrics of `N` lanes accumulated on all lanes at once: [`MetricsAcc::push`]'s
//! operations, lane by lane in the same order, so that each lane ends bitwise where a scalar
//! accumulator fed the same points would.

use crate::real::Pack;
use crate::sim::{Metrics, MetricsAcc, Outcome};

/// [`MetricsAcc`] of `N` lanes. Every lane takes every point: a lane that has diverged keeps
/// accumulating its (parked) points, which changes nothing of its result (a diverged run's
/// metrics are NaN, and an overflow at or after the step of divergence does not move it).
#[derive(Clone, Copy, Debug)]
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
    /// One past the index of the last point outside the band, as a float (exact below 2^53).
    out_end: L,
    overflow_at: [u64; N],
}

/// What [`LaneAcc::push`] takes of one grid point of `N` lanes (in the order of
/// [`MetricsAcc::push_squared`]).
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
    /// Accumulators for grid spacing `dt` and settling band `band` [rad], as
    /// [`MetricsAcc::new`].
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

    /// Add one grid point on every lane ([`MetricsAcc::push_squared`], lane-wise).
    #[inline(always)]
    pub fn push(&mut self, p: &LaneInput<L>) {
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

    /// The metrics of lane `i`, whose run ended with `outcome` ([`MetricsAcc::finish`]).
    pub fn finish(&self, i: usize, outcome: Outcome) -> Metrics {
        MetricsAcc::from_parts(
            self.dt,
            self.band,
            self.n,
            [
                self.sum_e2.lanes()[i],
                self.max_e.lanes()[i],
                self.last_e.lanes()[i],
                self.effort_int.lanes()[i],
                self.last_u2.lanes()[i],
                self.peak_u.lanes()[i],
                self.max_phi.lanes()[i],
            ],
            self.out_end.lanes()[i] as u64,
            self.overflow_at[i],
        )
        .finish(outcome)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::real::{F4, F8};

    /// Lanes fed distinct points end bitwise where scalar accumulators fed the same do,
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
            lanes.push(&p);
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
                let (a, b) = (lanes.finish(i, outcome), acc.finish(outcome));
                let bits = |m: Metrics| m.to_array().map(f64::to_bits);
                assert_eq!(bits(a), bits(b), "lane {i} {outcome:?}");
            }
        }
        // Lane 1 overflowed at point 201: a completed run there counts as diverged.
        assert!(lanes.finish(1, Outcome::Completed).diverged);
        assert!(!lanes.finish(0, Outcome::Completed).diverged);
    }

    #[test]
    fn four_and_eight_lanes_match_scalar_accumulators_bitwise() {
        lanes_match_scalars::<F4, 4>();
        lanes_match_scalars::<F8, 8>();
    }
}
