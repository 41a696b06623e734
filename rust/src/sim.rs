//! Closed-loop simulation: plant (2.2) + control law, integrated by RK4 with the law evaluated
//! at every stage; observers record or summarise each step.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use nalgebra::Vector4;

use crate::control::{ControlEval, Controller, LoopState, RefPieces};
use crate::disturbance::Disturbance;
use crate::error::{Error, Result};
pub use crate::metrics::{Metrics, MetricsAcc, Outcome};
use crate::model::Consts;
use crate::params::Params;
use crate::pool;
use crate::real::sin_cos;

/// Largest number of steps one run may take.
pub const MAX_STEPS: u64 = 2_000_000_000;
/// Largest number of recorded samples one run may hold.
pub const MAX_RECORDS: u64 = 20_000_000;

/// Steps between two looks at the cancellation flag (a power of two minus one, as a mask).
pub const CANCEL_CHECK_MASK: u64 = 1023;

/// Default band of the theta2 settling time [rad] ([`Options::settle_band`]).
pub const DEFAULT_SETTLE_BAND: f64 = 0.01;

/// Validated integration settings.
#[derive(Clone, Debug)]
pub struct Options {
    /// Step [s].
    pub dt: f64,
    /// Number of RK4 steps; the run covers `[0, n_steps * dt]`.
    pub n_steps: u64,
    /// The run diverges when an entry of the closed-loop state exceeds this in magnitude (or is
    /// not finite, whatever the bound, infinite included).
    pub state_bound: f64,
    /// When set and raised, runs stop early with [`Outcome::Cancelled`] (checked every 1024
    /// steps).
    pub cancel: Option<Arc<AtomicBool>>,
    /// When set, called by the run itself every 1024 steps (before it looks at `cancel`); the
    /// run stops with [`Outcome::Cancelled`] when it returns false. For a run on a thread that
    /// must look for something else meanwhile (signals), so that it needs no second thread.
    pub poll: Option<Poll>,
    /// Band of [`Metrics::t_settle_theta2`] on |theta2 - theta2*| [rad], finite and > 0
    /// ([`DEFAULT_SETTLE_BAND`] unless set by [`Options::with_settle_band`]).
    pub settle_band: f64,
}

impl Options {
    /// Validated construction.
    pub fn new(dt: f64, n_steps: u64, state_bound: f64) -> Result<Self> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Error::invalid(
                "dt",
                format!("must be finite and > 0, got {dt}"),
            ));
        }
        if n_steps == 0 || n_steps > MAX_STEPS {
            return Err(Error::invalid(
                "t_final",
                format!("needs 1..={MAX_STEPS} steps, got {n_steps}"),
            ));
        }
        if state_bound.is_nan() || state_bound <= 0.0 {
            return Err(Error::invalid(
                "state_bound",
                format!("must be > 0, got {state_bound}"),
            ));
        }
        Ok(Options {
            dt,
            n_steps,
            state_bound,
            cancel: None,
            poll: None,
            settle_band: DEFAULT_SETTLE_BAND,
        })
    }

    /// The same options with the settling band `band` [rad] (finite and > 0).
    pub fn with_settle_band(self, band: f64) -> Result<Self> {
        if !(band.is_finite() && band > 0.0) {
            return Err(Error::invalid(
                "settle_band",
                format!("must be finite and > 0 [rad], got {band}"),
            ));
        }
        Ok(Options {
            settle_band: band,
            ..self
        })
    }
}

/// A function a run calls every 1024 steps ([`Options::poll`]): false asks it to stop.
#[derive(Clone)]
pub struct Poll(pub Arc<dyn Fn() -> bool + Send + Sync>);

impl std::fmt::Debug for Poll {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Poll(..)")
    }
}

impl Options {
    /// Whether the run was asked to stop (looked at on grid points `k` with
    /// `k & CANCEL_CHECK_MASK == 0` only): [`Options::poll`] said so, or `cancel` is raised.
    #[inline(always)]
    pub fn cancelled_at(&self, k: u64) -> bool {
        k & CANCEL_CHECK_MASK == 0 && self.stop_requested()
    }

    #[inline(never)]
    #[cold]
    fn stop_requested(&self) -> bool {
        if let Some(p) = &self.poll {
            if !(p.0)() {
                return true;
            }
        }
        self.cancel
            .as_ref()
            .is_some_and(|c| c.load(Ordering::Relaxed))
    }
}

/// Receives the closed-loop state and the control evaluation at every grid time `k * dt`,
/// `k = 0..=n_steps` (only finite points are observed: state, inputs and desired q).
pub trait Observer<S: LoopState> {
    /// Called once per grid time.
    fn observe(&mut self, k: u64, t: f64, z: &S, ev: &ControlEval);
}

/// Whether a grid point with (finite, in-bound) coordinates `q` may be kept: the inputs `u`
/// and the desired `q_ref` are finite, and so are the squared norms the metrics take of them
/// (|e|^2, |u|^2) and the deflection. Otherwise the run has diverged at that point, whatever
/// the state bound.
#[inline(always)]
pub fn point_ok(q: &[f64; 4], u: &[f64; 3], q_ref: &[f64; 4]) -> bool {
    let e = [q[0] - q_ref[0], q[1] - q_ref[1], q[3] - q_ref[3]];
    let e2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2];
    let u2 = u[0] * u[0] + u[1] * u[1] + u[2] * u[2];
    // `x <= MAX` fails for infinities and NaN alike. The sums cover every entry of u and e.
    const MAX: f64 = f64::MAX;
    // `&` rather than `&&`: four comparisons and no branch between them.
    (e2 <= MAX) & (u2 <= MAX) & ((q[3] - q[2]).abs() <= MAX) & (q_ref[2].abs() <= MAX)
}

/// Closed-loop derivative and the control evaluation at `(t, z)`.
#[inline]
pub fn closed_loop<C: Controller>(
    ctrl: &C,
    plant: &Params,
    dist: &Disturbance,
    t: f64,
    z: &C::State,
) -> (C::State, ControlEval) {
    closed_loop_ref(ctrl, &Consts::new(plant), dist, t, &ctrl.reference(t), z)
}

/// [`closed_loop`] with the plant's constants and the controller's reference at `t` already
/// evaluated; one sincos of theta2 serves both the law and the plant.
#[inline(always)]
pub fn closed_loop_ref<C: Controller>(
    ctrl: &C,
    plant: &Consts<f64>,
    dist: &Disturbance,
    t: f64,
    r: &C::Ref,
    z: &C::State,
) -> (C::State, ControlEval) {
    closed_loop_sc(ctrl, plant, dist, t, r, z, sin_cos(z.q()[3]))
}

/// [`closed_loop_ref`] with `(sin, cos)` of theta2 of `z` already computed.
#[inline(always)]
pub fn closed_loop_sc<C: Controller>(
    ctrl: &C,
    plant: &Consts<f64>,
    dist: &Disturbance,
    t: f64,
    r: &C::Ref,
    z: &C::State,
    (s, c): (f64, f64),
) -> (C::State, ControlEval) {
    let q = z.q();
    let qd = z.qd();
    let ev = ctrl.eval_ref(r, z, s, c);
    let u = if dist.is_active() {
        ev.u + dist.eval(t)
    } else {
        ev.u
    };
    let qdd = Vector4::from(plant.accel(&q.into(), &qd.into(), &u.into(), s, c));
    (C::State::from_parts(&qd, &qdd, &ev.ext_dot), ev)
}

/// Integrate the closed loop from `x0`, feeding every grid point to `obs`.
///
/// On x86-64 CPUs with AVX2 the loop runs in a build compiled for it (chosen at run time, the
/// same IEEE operations in the same order, so the results do not depend on the choice). A run
/// of the nominal plant (the constants of the law's own model, bit for bit:
/// [`Controller::model_consts`]) without a disturbance runs a build that integrates the plant
/// with the law's own constants, where the compiler computes once what the law and the plant
/// both compute (the same operations on the same values, so the same results).
pub fn run<C: Controller, O: Observer<C::State>>(
    ctrl: &C,
    plant: &Params,
    dist: &Disturbance,
    x0: &[f64; 8],
    opts: &Options,
    obs: &mut O,
) -> Outcome {
    let plant = &Consts::new(plant);
    let nominal = !dist.is_active() && ctrl.model_consts().is_some_and(|m| m.same_bits(plant));
    #[cfg(target_arch = "x86_64")]
    {
        if crate::real::has_avx2_fma() {
            // SAFETY: both features were just detected on this CPU.
            return unsafe {
                if nominal {
                    run_avx2::<C, O, true>(ctrl, plant, dist, x0, opts, obs)
                } else {
                    run_avx2::<C, O, false>(ctrl, plant, dist, x0, opts, obs)
                }
            };
        }
    }
    if nominal {
        run_impl::<C, O, true>(ctrl, plant, dist, x0, opts, obs)
    } else {
        run_impl::<C, O, false>(ctrl, plant, dist, x0, opts, obs)
    }
}

/// [`run_impl`] compiled for AVX2.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn run_avx2<C: Controller, O: Observer<C::State>, const NOMINAL: bool>(
    ctrl: &C,
    plant: &Consts<f64>,
    dist: &Disturbance,
    x0: &[f64; 8],
    opts: &Options,
    obs: &mut O,
) -> Outcome {
    run_impl::<C, O, NOMINAL>(ctrl, plant, dist, x0, opts, obs)
}

/// Steps whose references are evaluated ahead, together, before the state loop consumes them.
pub const REF_BLOCK: usize = 64;
const _: () = assert!(
    REF_BLOCK % 2 == 0,
    "the references' pieces span pairs of steps"
);

/// The stage times of steps `k0 .. k0 + m` (`m <= REF_BLOCK`), two per step: `t_k + h/2` at
/// `2 j` and `t_{k+1}` at `2 j + 1`, computed exactly as the state loop computes them.
#[inline(always)]
pub(crate) fn stage_times(ts: &mut [f64; 2 * REF_BLOCK], k0: u64, m: usize, h: f64) {
    let half = 0.5 * h;
    for j in 0..m {
        let k = k0 + j as u64;
        ts[2 * j] = k as f64 * h + half;
        ts[2 * j + 1] = (k + 1) as f64 * h;
    }
}

/// `(sin, cos)` of the theta2 `theta2()` of a later stage's argument, computed now where the law
/// computes them one stage ahead (`Controller::SINCOS_AHEAD`); `None` (left to the stage) else.
#[inline(always)]
fn sc_ahead<C: Controller>(theta2: impl FnOnce() -> f64) -> Option<(f64, f64)> {
    C::SINCOS_AHEAD.then(|| sin_cos(theta2()))
}

/// The stage's `(sin, cos)` of theta2 of its argument `z`: computed ahead, or now.
#[inline(always)]
fn sc_of<S: LoopState>(ahead: Option<(f64, f64)>, z: &S) -> (f64, f64) {
    ahead.unwrap_or_else(|| sin_cos(z.q()[3]))
}

/// The loop of [`run`] with the plant's constants; `NOMINAL`: they are the law's own model's
/// ([`Controller::model_consts`]) and `dist` is inactive.
#[inline(always)]
fn run_impl<C: Controller, O: Observer<C::State>, const NOMINAL: bool>(
    ctrl: &C,
    plant: &Consts<f64>,
    dist: &Disturbance,
    x0: &[f64; 8],
    opts: &Options,
    obs: &mut O,
) -> Outcome {
    let h = opts.dt;
    let half = 0.5 * h;
    let (plant, dist) = match ctrl.model_consts() {
        Some(model) if NOMINAL => (model, &Disturbance::none()),
        _ => (plant, dist),
    };
    let mut z = ctrl.initial(x0);
    // The reference at the first step of a block (the last of the block before, carried over);
    // later steps read theirs from the block's buffer in place, without copying.
    let mut r_first = ctrl.reference(0.0);
    // The state-independent part of every stage (the reference at t + h/2 and t + h) is
    // evaluated ahead, out of the RK4 dependency chain: while the state loop runs through one
    // block of steps, the references of the next block are evaluated four stage times every
    // two steps (at once, or in pieces between the stages: `Controller::REF_PIECES`), or one
    // after the second and the fourth stage of each step (`Controller::REF_AHEAD_FOUR`):
    // independent work the CPU overlaps with the chain, into the other buffer.
    let n = opts.n_steps;
    let block_len = |k0: u64| (n - k0).min(REF_BLOCK as u64) as usize;
    let mut ts = [[0.0; 2 * REF_BLOCK]; 2];
    let mut refs = [[r_first; 2 * REF_BLOCK]; 2];
    let mut cur = 0;
    stage_times(&mut ts[0], 0, block_len(0), h);
    let m0 = 2 * block_len(0);
    ctrl.reference_block(&ts[0][..m0], &mut refs[0][..m0]);
    let mut work = RefPieces::default();
    let mut sc_now = sc_ahead::<C>(|| z.q()[3]);
    let mut k0 = 0;
    while k0 < n {
        let m = block_len(k0);
        let k1 = k0 + m as u64;
        let ahead = if k1 < n { 2 * block_len(k1) } else { 0 };
        let (done, next_block) = refs.split_at_mut(1);
        let (now_refs, next_refs) = if cur == 0 {
            (&done[0], &mut next_block[0])
        } else {
            (&next_block[0], &mut done[0])
        };
        let (ts_a, ts_b) = ts.split_at_mut(1);
        let (now_ts, next_ts) = if cur == 0 {
            (&ts_a[0], &mut ts_b[0])
        } else {
            (&ts_b[0], &mut ts_a[0])
        };
        if ahead > 0 {
            stage_times(next_ts, k1, ahead / 2, h);
        }
        // The references of the next block in pieces (`Controller::REF_PIECES`) where they
        // may be in motion, at once where they are copies of the held one.
        let in_pieces = C::REF_PIECES && ahead > 0 && ctrl.reference_may_move(&next_ts[..ahead]);
        // The steps of the block, written once and compiled twice, with and without the
        // pieces: at rest the loop runs the code that has none (their mere presence measured a
        // few per cent dearer there).
        macro_rules! block_steps {
            ($in_pieces:expr) => {
                for j in 0..m {
                    let k = k0 + j as u64;
                    if opts.cancelled_at(k) {
                        return Outcome::Cancelled { step: k };
                    }
                    // Four stage times of the next block every two steps in pieces, after the
                    // second and the fourth stage of steps j and j + 1; or else at once, or
                    // one after the second and one after the fourth stage of every step
                    // (`Controller::REF_AHEAD_FOUR`).
                    let a = 2 * (j & !1);
                    let pieces = $in_pieces && a + 4 <= ahead;
                    // Each call with its piece known where it is compiled, so that it inlines
                    // to that piece alone.
                    macro_rules! piece {
                        ($p:expr) => {
                            if pieces {
                                let ts4 = next_ts[a..a + 4].try_into().expect("four times");
                                let out = &mut next_refs[a..a + 4];
                                if j & 1 == 0 {
                                    ctrl.reference_piece(ts4, out, &mut work, $p);
                                } else {
                                    ctrl.reference_piece(ts4, out, &mut work, 2 + $p);
                                }
                            }
                        };
                    }
                    if C::REF_AHEAD_FOUR && !pieces && j & 1 == 0 && a < ahead {
                        let e = (a + 4).min(ahead);
                        ctrl.reference_block(&next_ts[a..e], &mut next_refs[a..e]);
                    }
                    // Stage times t, t + h/2 (twice) and t + h; the reference at t + h is the
                    // next step's at t.
                    let t = k as f64 * h;
                    let t_mid = now_ts[2 * j];
                    let t_next = now_ts[2 * j + 1];
                    let r_now = if j == 0 {
                        &r_first
                    } else {
                        &now_refs[2 * j - 1]
                    };
                    // The sin and cos of theta2 of each stage's argument, one stage ahead where
                    // the law says so (`Controller::SINCOS_AHEAD`): that theta2 is z's plus a
                    // multiple of the theta2' of the stage before's argument (the derivative
                    // copies qd), known before that stage's law runs. The same operations as
                    // the argument's own entry, so the same bits.
                    let th2 = z.q()[3];
                    let sc2 = sc_ahead::<C>(|| th2 + z.qd()[3] * half);
                    let sc1 = sc_of(sc_now, &z);
                    let (k1, ev) = closed_loop_sc(ctrl, plant, dist, t, r_now, &z, sc1);
                    if !point_ok(&z.q().into(), &ev.u.into(), &ev.q_ref.into()) {
                        return Outcome::Diverged { step: k, t };
                    }
                    obs.observe(k, t, &z, &ev);
                    let r_mid = &now_refs[2 * j];
                    let r_next = &now_refs[2 * j + 1];
                    let z2 = z + k1 * half;
                    let sc3 = sc_ahead::<C>(|| th2 + z2.qd()[3] * half);
                    let sc2 = sc_of(sc2, &z2);
                    let (k2, _) = closed_loop_sc(ctrl, plant, dist, t_mid, r_mid, &z2, sc2);
                    piece!(0);
                    if !C::REF_AHEAD_FOUR && !pieces && 2 * j < ahead {
                        next_refs[2 * j] = ctrl.reference(next_ts[2 * j]);
                    }
                    let z3 = z + k2 * half;
                    let sc4 = sc_ahead::<C>(|| th2 + z3.qd()[3] * h);
                    let sc3 = sc_of(sc3, &z3);
                    let (k3, _) = closed_loop_sc(ctrl, plant, dist, t_mid, r_mid, &z3, sc3);
                    let z4 = z + k3 * h;
                    let sc_next = sc_ahead::<C>(|| {
                        let w = [z.qd()[3], z2.qd()[3], z3.qd()[3], z4.qd()[3]];
                        th2 + (w[0] + (w[1] + w[2]) * 2.0 + w[3]) * (h / 6.0)
                    });
                    let sc4 = sc_of(sc4, &z4);
                    let (k4, _) = closed_loop_sc(ctrl, plant, dist, t_next, r_next, &z4, sc4);
                    piece!(1);
                    if !C::REF_AHEAD_FOUR && !pieces && 2 * j + 1 < ahead {
                        next_refs[2 * j + 1] = ctrl.reference(next_ts[2 * j + 1]);
                    }
                    let next = z + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0);
                    if !next.within(opts.state_bound) {
                        return Outcome::Diverged {
                            step: k + 1,
                            t: (k + 1) as f64 * h,
                        };
                    }
                    z = next;
                    sc_now = sc_next;
                }
            };
        }
        if in_pieces {
            block_steps!(true);
        } else {
            block_steps!(false);
        }
        // A short last block leaves references of the next block still to do. (The pieces of
        // a pair of steps never straddle the end of a block: a block with a next one is
        // `REF_BLOCK` steps long, an even number.)
        let done_ahead = if C::REF_AHEAD_FOUR || in_pieces {
            2 * m.div_ceil(2) * 2
        } else {
            2 * m
        };
        if done_ahead < ahead {
            ctrl.reference_block(
                &next_ts[done_ahead..ahead],
                &mut next_refs[done_ahead..ahead],
            );
        }
        r_first = now_refs[2 * m - 1];
        cur ^= 1;
        k0 = k1;
    }
    let t = opts.n_steps as f64 * h;
    let (_, ev) = closed_loop_ref(ctrl, plant, dist, t, &r_first, &z);
    if !point_ok(&z.q().into(), &ev.u.into(), &ev.q_ref.into()) {
        return Outcome::Diverged {
            step: opts.n_steps,
            t,
        };
    }
    obs.observe(opts.n_steps, t, &z, &ev);
    Outcome::Completed
}

/// Keeps every `every`-th grid point: `t[i] = i * dt * every`.
#[derive(Clone, Debug, Default)]
pub struct Recorder {
    every: u64,
    /// Grid points until the next recorded one (avoids a division per step).
    countdown: u64,
    dt: f64,
    has_ext: bool,
    /// Times [s], (n,).
    pub t: Vec<f64>,
    /// q row-major, (n, 4).
    pub q: Vec<f64>,
    /// qd row-major, (n, 4).
    pub qd: Vec<f64>,
    /// u row-major, (n, 3).
    pub u: Vec<f64>,
    /// q_ref row-major, (n, 4).
    pub q_ref: Vec<f64>,
    /// Extension state row-major, (n, 4); empty without an extension.
    pub ext: Vec<f64>,
}

impl Recorder {
    /// A recorder for `n_steps` steps keeping every `every`-th point.
    pub fn new(opts: &Options, every: u64, has_ext: bool) -> Result<Self> {
        if every == 0 {
            return Err(Error::invalid("record_every", "must be >= 1"));
        }
        let n = opts.n_steps / every + 1;
        if n > MAX_RECORDS {
            return Err(Error::invalid(
                "record_every",
                format!("the run would record {n} samples, over the cap of {MAX_RECORDS}"),
            ));
        }
        let n = n as usize;
        // Allocated up front and fallibly (a refused allocation is an error, not an abort),
        // from the buffers of results no longer used where there are some (`crate::pool`).
        Ok(Recorder {
            every,
            countdown: 0,
            dt: opts.dt,
            has_ext,
            t: pool::take("t", n)?,
            q: pool::take("q", 4 * n)?,
            qd: pool::take("qdot", 4 * n)?,
            u: pool::take("u", 3 * n)?,
            q_ref: pool::take("q_ref", 4 * n)?,
            ext: pool::take("extension", if has_ext { 4 * n } else { 0 })?,
        })
    }

    /// Number of recorded samples.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// No samples recorded.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }
}

impl<S: LoopState> Observer<S> for Recorder {
    // Always inlined: called once per step, where a call left out of line cost the loop a few
    // per cent.
    #[inline(always)]
    fn observe(&mut self, _k: u64, _t: f64, z: &S, ev: &ControlEval) {
        if self.countdown != 0 {
            self.countdown -= 1;
            return;
        }
        self.countdown = self.every - 1;
        // Grid points arrive in order 0, 1, 2, ...: this is record i = len.
        let i = self.t.len();
        self.t.push(i as f64 * self.dt * self.every as f64);
        self.q.extend_from_slice(z.q().as_slice());
        self.qd.extend_from_slice(z.qd().as_slice());
        self.u.extend_from_slice(ev.u.as_slice());
        self.q_ref.extend_from_slice(ev.q_ref.as_slice());
        if self.has_ext {
            self.ext.extend_from_slice(z.ext().as_slice());
        }
    }
}

impl<S: LoopState> Observer<S> for MetricsAcc {
    // Always inlined, as `Recorder::observe`: called once per step.
    #[inline(always)]
    fn observe(&mut self, _k: u64, _t: f64, z: &S, ev: &ControlEval) {
        let q: Vector4<f64> = z.q();
        let r = &ev.q_ref;
        self.push(
            [q[0] - r[0], q[1] - r[1], q[3] - r[3]],
            [ev.u[0], ev.u[1], ev.u[2]],
            q[3] - q[2],
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{Flatness, Passivity};
    use crate::model::energy;
    use crate::trajectory::Trajectory;

    fn paper_plan() -> Trajectory {
        let th = std::f64::consts::FRAC_PI_4;
        crate::trajectory::rest_to_rest_tour(&[[0.5, 0.5, th], [1.5, 1.5, th]], &[10.0, 30.0])
            .unwrap()
    }

    struct Energy(Vec<f64>, Params);
    impl<S: LoopState> Observer<S> for Energy {
        fn observe(&mut self, _k: u64, _t: f64, z: &S, _ev: &ControlEval) {
            self.0.push(energy(&self.1, &z.q(), &z.qd()));
        }
    }

    /// A controller that applies nothing: the free plant.
    struct Free(Params);
    impl Controller for Free {
        type State = nalgebra::SVector<f64, 8>;
        type Ref = ();
        fn params(&self) -> &Params {
            &self.0
        }
        fn initial(&self, x0: &[f64; 8]) -> Self::State {
            Self::State::from_column_slice(x0)
        }
        fn reference(&self, _t: f64) {}
        fn q_ref(_r: &()) -> Vector4<f64> {
            Vector4::zeros()
        }
        fn law_with<T: crate::real::Real>(
            &self,
            _g: &[T; crate::control::GAIN_LEN],
            _r: &(),
            _z: &[T; 12],
            _s: T,
            _c: T,
        ) -> ([T; 3], [T; 4]) {
            ([T::splat(0.0); 3], [T::splat(0.0); 4])
        }
    }

    /// The loop as written before the references were evaluated ahead: one reference per
    /// stage time, evaluated when the stage needs it.
    fn run_per_stage<C: Controller>(c: &C, p: &Params, x0: &[f64; 8], opts: &Options) -> Recorder {
        let mut rec = Recorder::new(opts, 1, C::State::DIM == 12).unwrap();
        let (h, half) = (opts.dt, 0.5 * opts.dt);
        let (k_p, none) = (Consts::new(p), Disturbance::none());
        let mut z = c.initial(x0);
        for k in 0..opts.n_steps {
            let t = k as f64 * h;
            let (t_mid, t_next) = (t + half, (k + 1) as f64 * h);
            let (k1, ev) = closed_loop_ref(c, &k_p, &none, t, &c.reference(t), &z);
            rec.observe(k, t, &z, &ev);
            let r_mid = c.reference(t_mid);
            let (k2, _) = closed_loop_ref(c, &k_p, &none, t_mid, &r_mid, &(z + k1 * half));
            let (k3, _) = closed_loop_ref(c, &k_p, &none, t_mid, &r_mid, &(z + k2 * half));
            let r_next = c.reference(t_next);
            let (k4, _) = closed_loop_ref(c, &k_p, &none, t_next, &r_next, &(z + k3 * h));
            z = z + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0);
        }
        let t = opts.n_steps as f64 * h;
        let (_, ev) = closed_loop_ref(c, &k_p, &none, t, &c.reference(t), &z);
        rec.observe(opts.n_steps, t, &z, &ev);
        rec
    }

    fn same_bits(a: &Recorder, b: &Recorder) {
        for (x, y) in [(&a.t, &b.t), (&a.q, &b.q), (&a.qd, &b.qd), (&a.u, &b.u)]
            .into_iter()
            .chain([(&a.q_ref, &b.q_ref), (&a.ext, &b.ext)])
        {
            assert_eq!(x.len(), y.len());
            assert!(x.iter().zip(y).all(|(u, v)| u.to_bits() == v.to_bits()));
        }
    }

    #[test]
    fn references_evaluated_ahead_give_the_per_stage_loop_bitwise() {
        let p = Params::default();
        let x0 = [0.4, 0.4, 0.6, 0.6, 0.0, 0.0, 0.0, 0.0];
        // Not a whole number of blocks; through the rest before, the motion and the rest after.
        let opts = Options::new(2.5e-3, 13_001, 1e6).unwrap();
        let pbc = Passivity::new(p, paper_plan(), [1.0; 4], [10.0, 10.0, 2.0]).unwrap();
        let mut rec = Recorder::new(&opts, 1, false).unwrap();
        let out = run(&pbc, &p, &Disturbance::none(), &x0, &opts, &mut rec);
        assert_eq!(out, Outcome::Completed);
        same_bits(&rec, &run_per_stage(&pbc, &p, &x0, &opts));
        let beta = [[16.0, 32.0, 24.0, 8.0]; 3];
        let flat = Flatness::new(p, paper_plan(), beta, [0.0; 4]).unwrap();
        let mut rec = Recorder::new(&opts, 1, true).unwrap();
        let out = run(&flat, &p, &Disturbance::none(), &x0, &opts, &mut rec);
        assert_eq!(out, Outcome::Completed);
        same_bits(&rec, &run_per_stage(&flat, &p, &x0, &opts));
    }

    #[test]
    fn the_nominal_plant_build_is_the_general_loop_bitwise_and_only_for_it() {
        let p = Params::default();
        let x0 = [0.4, 0.4, 0.6, 0.6, 0.0, 0.1, 0.0, -0.1];
        let opts = Options::new(2.5e-3, 13_001, 1e6).unwrap();
        let beta = [[16.0, 32.0, 24.0, 8.0]; 3];
        let flat = Flatness::new(p, paper_plan(), beta, [0.0; 4]).unwrap();
        let none = Disturbance::none();
        let general = |plant: &Params, dist: &Disturbance| {
            let mut rec = Recorder::new(&opts, 1, true).unwrap();
            let plant = &Consts::new(plant);
            let out = run_impl::<_, _, false>(&flat, plant, dist, &x0, &opts, &mut rec);
            assert_eq!(out, Outcome::Completed);
            rec
        };
        let via_run = |plant: &Params, dist: &Disturbance| {
            let mut rec = Recorder::new(&opts, 1, true).unwrap();
            assert_eq!(
                run(&flat, plant, dist, &x0, &opts, &mut rec),
                Outcome::Completed
            );
            rec
        };
        // The nominal plant: `run` takes the nominal build; the same bits as the general loop.
        let nominal = via_run(&p, &none);
        same_bits(&nominal, &general(&p, &none));
        // Another plant, or a disturbance: the general loop (and other results).
        let heavier = Params {
            mass_base: p.mass_base * 1.1,
            ..p
        };
        let other = via_run(&heavier, &none);
        same_bits(&other, &general(&heavier, &none));
        assert_ne!(other.q, nominal.q);
        let mut d = [0.0; 18];
        d[0] = 0.05;
        let dist = Disturbance::from_slice(&d).unwrap();
        let pushed = via_run(&p, &dist);
        same_bits(&pushed, &general(&p, &dist));
        assert_ne!(pushed.q, nominal.q);
    }

    #[test]
    fn free_plant_conserves_energy_with_fourth_order_drift() {
        let p = Params::default();
        let x0 = [0.0, 0.0, 0.3, -0.4, 0.2, -0.1, 0.5, 1.0];
        let drift = |dt: f64| {
            let opts = Options::new(dt, (1.0 / dt).round() as u64, 1e6).unwrap();
            let mut obs = Energy(Vec::new(), p);
            run(&Free(p), &p, &Disturbance::none(), &x0, &opts, &mut obs);
            obs.0
                .iter()
                .map(|e| (e - obs.0[0]).abs())
                .fold(0.0, f64::max)
        };
        let (d1, d2) = (drift(0.002), drift(0.001));
        assert!(d1 < 1e-8, "drift {d1}");
        let ratio = d1 / d2;
        assert!((14.0..18.0).contains(&ratio), "ratio {ratio}");
    }

    #[test]
    fn flatness_tracks_exactly_from_matched_state() {
        let p = Params::default();
        let traj = paper_plan();
        let th = std::f64::consts::FRAC_PI_4;
        let beta = [[16.0, 32.0, 24.0, 8.0]; 3];
        let c = Flatness::new(p, traj, beta, [0.0; 4]).unwrap();
        let opts = Options::new(1e-3, 40_000, 1e6).unwrap();
        let mut acc = MetricsAcc::new(1e-3, DEFAULT_SETTLE_BAND);
        let out = run(
            &c,
            &p,
            &Disturbance::none(),
            &[0.5, 0.5, th, th, 0.0, 0.0, 0.0, 0.0],
            &opts,
            &mut acc,
        );
        assert_eq!(out, Outcome::Completed);
        let m = acc.finish(out);
        assert!(m.max_error < 1e-8, "max error {}", m.max_error);
    }

    #[test]
    fn pbc_converges_from_the_paper_initial_condition() {
        let p = Params::default();
        let c = Passivity::new(p, paper_plan(), [1.0; 4], [10.0, 10.0, 2.0]).unwrap();
        let opts = Options::new(1e-3, 60_000, 1e6).unwrap();
        let mut rec = Recorder::new(&opts, 1000, false).unwrap();
        let out = run(
            &c,
            &p,
            &Disturbance::none(),
            &[0.4, 0.4, 0.6, 0.6, 0.0, 0.0, 0.0, 0.0],
            &opts,
            &mut rec,
        );
        assert_eq!(out, Outcome::Completed);
        assert_eq!(rec.len(), 61);
        let last = rec.len() - 1;
        for i in [0, 1, 3] {
            assert!((rec.q[4 * last + i] - rec.q_ref[4 * last + i]).abs() < 0.05);
        }
    }

    #[test]
    fn divergence_is_reported_with_its_time() {
        let p = Params::default();
        let mut f = Free(p);
        f.0 = p;
        let opts = Options::new(1e-2, 1000, 1.005).unwrap();
        let mut rec = Recorder::new(&opts, 1, false).unwrap();
        // Constant velocity 1 m/s in xB leaves the bound 1.005 m at t = 1.01 s.
        let out = run(
            &f,
            &p,
            &Disturbance::none(),
            &[0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
            &opts,
            &mut rec,
        );
        match out {
            Outcome::Diverged { step, t } => {
                assert_eq!(step, 101);
                assert!((t - 1.01).abs() < 1e-12);
                assert_eq!(rec.len(), 101);
            }
            other => panic!("should diverge, got {other:?}"),
        }
    }

    #[test]
    fn a_raised_flag_cancels_the_run() {
        let p = Params::default();
        let c = Passivity::new(p, paper_plan(), [1.0; 4], [10.0, 10.0, 2.0]).unwrap();
        let mut opts = Options::new(1e-3, 40_000, 1e6).unwrap();
        let flag = Arc::new(AtomicBool::new(false));
        opts.cancel = Some(Arc::clone(&flag));
        let x0 = [0.4, 0.4, 0.6, 0.6, 0.0, 0.0, 0.0, 0.0];
        let mut acc = MetricsAcc::new(1e-3, DEFAULT_SETTLE_BAND);
        assert_eq!(
            run(&c, &p, &Disturbance::none(), &x0, &opts, &mut acc),
            Outcome::Completed
        );
        flag.store(true, Ordering::Relaxed);
        let mut acc = MetricsAcc::new(1e-3, DEFAULT_SETTLE_BAND);
        let out = run(&c, &p, &Disturbance::none(), &x0, &opts, &mut acc);
        assert_eq!(out, Outcome::Cancelled { step: 0 });
        assert!(acc.finish(out).rms_error.is_nan());
    }

    #[test]
    fn the_run_polls_every_1024_steps_and_stops_when_told() {
        use std::sync::atomic::AtomicUsize;
        let p = Params::default();
        let c = Passivity::new(p, paper_plan(), [1.0; 4], [10.0, 10.0, 2.0]).unwrap();
        let x0 = [0.4, 0.4, 0.6, 0.6, 0.0, 0.0, 0.0, 0.0];
        let calls = Arc::new(AtomicUsize::new(0));
        let mut opts = Options::new(1e-3, 5000, 1e6).unwrap();
        let seen = Arc::clone(&calls);
        opts.poll = Some(Poll(Arc::new(move || {
            seen.fetch_add(1, Ordering::Relaxed);
            true
        })));
        let mut rec = Recorder::new(&opts, 1, false).unwrap();
        assert_eq!(
            run(&c, &p, &Disturbance::none(), &x0, &opts, &mut rec),
            Outcome::Completed
        );
        // Steps 0, 1024, 2048, 3072, 4096.
        assert_eq!(calls.load(Ordering::Relaxed), 5);
        // Polling changes nothing of the run.
        let mut plain = Recorder::new(&Options::new(1e-3, 5000, 1e6).unwrap(), 1, false).unwrap();
        let quiet = Options::new(1e-3, 5000, 1e6).unwrap();
        run(&c, &p, &Disturbance::none(), &x0, &quiet, &mut plain);
        assert_eq!(plain.q, rec.q);
        // Told to stop at its third look: cancelled at step 2048, what came before kept.
        let left = Arc::new(AtomicUsize::new(2));
        opts.poll = Some(Poll(Arc::new(move || {
            left.fetch_sub(1, Ordering::Relaxed) > 0
        })));
        let mut rec = Recorder::new(&opts, 1, false).unwrap();
        let out = run(&c, &p, &Disturbance::none(), &x0, &opts, &mut rec);
        assert_eq!(out, Outcome::Cancelled { step: 2048 });
        assert_eq!(rec.len(), 2048);
    }

    #[test]
    fn an_infinite_bound_still_stops_at_the_first_non_finite_state() {
        let p = Params::default();
        let opts = Options::new(1e-2, 1000, f64::INFINITY).unwrap();
        let mut rec = Recorder::new(&opts, 1, false).unwrap();
        // The free plant at 1e308 m/s: xB overflows to infinity after a few steps.
        let x0 = [1e308, 0.0, 0.0, 0.0, 1e308, 0.0, 0.0, 0.0];
        let out = run(&Free(p), &p, &Disturbance::none(), &x0, &opts, &mut rec);
        match out {
            Outcome::Diverged { step, .. } => assert_eq!(step as usize, rec.len()),
            other => panic!("should diverge, got {other:?}"),
        }
        for v in [&rec.t, &rec.q, &rec.qd, &rec.u, &rec.q_ref] {
            assert!(v.iter().all(|x| x.is_finite()));
        }
        let mut acc = MetricsAcc::new(1e-2, DEFAULT_SETTLE_BAND);
        let out = run(&Free(p), &p, &Disturbance::none(), &x0, &opts, &mut acc);
        let m = acc.finish(out);
        assert!(m.diverged && m.rms_error.is_nan());
    }

    #[test]
    fn overflowing_metric_sums_count_as_divergence() {
        let mut acc = MetricsAcc::new(1.0, DEFAULT_SETTLE_BAND);
        acc.push([0.0; 3], [1e153, 0.0, 0.0], 0.0);
        acc.push([0.0; 3], [1e153, 0.0, 0.0], 0.0);
        let ok = acc.finish(Outcome::Completed);
        assert!(!ok.diverged && ok.effort_l2.is_finite());
        for _ in 0..1000 {
            acc.push([1e153, 0.0, 0.0], [0.0; 3], 0.0);
        }
        let m = acc.finish(Outcome::Completed);
        assert!(m.diverged && m.rms_error.is_nan() && m.t_diverged > 1.0);
        let early = acc.finish(Outcome::Diverged {
            step: 5000,
            t: 5000.0,
        });
        assert_eq!(early.t_diverged, m.t_diverged);
    }

    #[test]
    fn settling_time_is_the_point_after_the_last_one_outside_the_band() {
        let dt = 0.5;
        let run_of = |e2s: &[f64], band: f64| {
            let mut acc = MetricsAcc::new(dt, band);
            for &e in e2s {
                acc.push([0.0, 0.0, e], [0.0; 3], 0.0);
            }
            acc.finish(Outcome::Completed).t_settle_theta2
        };
        // Outside at points 0 and 2 (|-0.3| > 0.1, a negative error counts by its magnitude),
        // on the band at point 3 (inside): settled from point 3, t = 1.5 s.
        let e = [-0.3, 0.05, 0.2, 0.1, 0.0];
        assert_eq!(run_of(&e, 0.1), 1.5);
        assert_eq!(run_of(&e, 0.25), 0.5);
        assert_eq!(run_of(&e, 1.0), 0.0);
        assert_eq!(run_of(&[0.0, 0.0, 0.2], 0.1), f64::INFINITY);
        // Non-increasing in the band.
        let mut last = f64::INFINITY;
        for band in [0.01, 0.06, 0.15, 0.25, 0.35] {
            let t = run_of(&e, band);
            assert!(t <= last, "band {band}: {t} > {last}");
            last = t;
        }
        // Undefined for diverged or cancelled runs.
        let mut acc = MetricsAcc::new(dt, 0.1);
        acc.push([0.0; 3], [0.0; 3], 0.0);
        assert!(acc
            .finish(Outcome::Diverged { step: 1, t: dt })
            .t_settle_theta2
            .is_nan());
        assert!(acc
            .finish(Outcome::Cancelled { step: 1 })
            .t_settle_theta2
            .is_nan());
        let m = acc.finish(Outcome::Completed);
        assert_eq!(m.to_array()[Metrics::COUNT - 1], m.t_settle_theta2);
    }

    #[test]
    fn settle_band_is_validated() {
        let opts = Options::new(0.1, 10, 1.0).unwrap();
        assert_eq!(opts.settle_band, DEFAULT_SETTLE_BAND);
        for bad in [0.0, -0.1, f64::NAN, f64::INFINITY] {
            let e = opts.clone().with_settle_band(bad).unwrap_err();
            assert_eq!(e.field(), "settle_band");
        }
        assert_eq!(opts.with_settle_band(0.2).unwrap().settle_band, 0.2);
    }

    #[test]
    fn options_reject_bad_values() {
        assert_eq!(Options::new(0.0, 10, 1.0).unwrap_err().field(), "dt");
        assert_eq!(Options::new(f64::NAN, 10, 1.0).unwrap_err().field(), "dt");
        assert_eq!(Options::new(0.1, 0, 1.0).unwrap_err().field(), "t_final");
        assert_eq!(
            Options::new(0.1, MAX_STEPS + 1, 1.0).unwrap_err().field(),
            "t_final"
        );
    }
}
