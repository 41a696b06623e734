//! The sampled-data loop of four or eight Monte-Carlo samples in SIMD lanes: the plant's RK4 stages
//! and the law at each sampling instant evaluated on all lanes at once, everything else (the
//! measurement, the delay line, the clip, the metrics) per lane with the scalar loop's
//! operations in the scalar loop's order, so that each lane is bitwise the scalar run of its
//! sample ([`super::run_sampled`]).

// Lanes are addressed by their number across several per-lane arrays at once.
#![allow(clippy::needless_range_loop)]

use super::{DelayLine, GridRefs, NoiseBlock, Sampling};
use crate::batch::{lane_gains, LanePoint};
use crate::control::{lanes_within, Controller, LoopState, GAIN_LEN};
use crate::disturbance::Disturbance;
use crate::integrate::lanes_axpy;
use crate::metrics::LaneAcc;
use crate::model::Consts;
use crate::noise;
use crate::params::Params;
use crate::real::{array_of, Pack, LANES};
use crate::sim::{Metrics, Options, Outcome};

/// What one lane of the sampled lanes kernel needs of its sample.
#[derive(Clone, Copy, Debug)]
pub struct LaneSample<'a> {
    /// Plant parameters.
    pub plant: &'a Params,
    /// Initial plant state.
    pub x0: &'a [f64; 8],
    /// Input disturbance.
    pub dist: &'a Disturbance,
    /// Sampled-data settings (steps per period, rate and delay the same in every lane).
    pub smp: &'a Sampling,
    /// Noise stream index.
    pub index: u64,
    /// Packed gains of the law (None: the controller's own).
    pub gains: Option<[f64; GAIN_LEN]>,
}

/// Whether a group of samples may share the lanes kernel: the same steps per period, rate
/// and delay (the sampling instants and the delay line are common).
pub fn compatible(group: &[LaneSample<'_>]) -> bool {
    group.windows(2).all(|w| {
        let (a, b) = (w[0].smp, w[1].smp);
        a.steps_per_period == b.steps_per_period
            && a.rate.to_bits() == b.rate.to_bits()
            && a.delay == b.delay
    })
}

/// The plant state of the lanes and the three lagged inputs.
type Z<L> = [L; 11];

/// What the plant derivative of `N` lanes needs besides the state: the held (clipped)
/// commands, the lags and the disturbances.
struct Held<'a, L, const N: usize> {
    /// The commands, lane-wise (constant over a step).
    target: [L; 3],
    lag: [bool; N],
    any_lag: bool,
    /// Every lane lagged: no select needed.
    all_lag: bool,
    /// 1 / tau on the lagged lanes, 0 on the others.
    inv_tau: L,
    dists: [&'a Disturbance; N],
    any_dist: bool,
}

/// `a` on the lanes of `m`, `b` on the others.
#[inline(always)]
fn select<L: Pack<N>, const N: usize>(m: &[bool; N], a: L, b: L) -> L {
    let (a, b) = (a.lanes(), b.lanes());
    L::from_fn(|i| if m[i] { a[i] } else { b[i] })
}

/// `a` on the lagged lanes, `b` on the others (no select when every lane lags).
#[inline(always)]
fn lag_select<L: Pack<N>, const N: usize>(held: &Held<'_, L, N>, a: L, b: L) -> L {
    if held.all_lag {
        a
    } else {
        select(&held.lag, a, b)
    }
}

/// The inputs the plant receives: the lag's state on the lagged lanes, the held command on
/// the others.
#[inline(always)]
fn applied<L: Pack<N>, const N: usize>(held: &Held<'_, L, N>, z: &Z<L>) -> [L; 3] {
    if !held.any_lag {
        return held.target;
    }
    array_of(|j| lag_select(held, z[8 + j], held.target[j]))
}

/// Plant derivative of `N` lanes with the held commands (the scalar `plant_deriv`, lane by
/// lane, in the same order of operations).
#[inline(always)]
fn deriv<L: Pack<N>, const N: usize>(
    plant: &Consts<L>,
    held: &Held<'_, L, N>,
    t: f64,
    z: &Z<L>,
) -> Z<L> {
    let zero = L::splat(0.0);
    let mut u = applied(held, z);
    if held.any_dist {
        for i in (0..N).filter(|&i| held.dists[i].is_active()) {
            let d = held.dists[i].eval(t);
            for j in 0..3 {
                u[j].lanes_mut()[i] += d[j];
            }
        }
    }
    let (s, c) = z[3].sin_cos();
    let qdd = plant.accel(
        &[z[0], z[1], z[2], z[3]],
        &[z[4], z[5], z[6], z[7]],
        &u,
        s,
        c,
    );
    let mut out = [zero; 11];
    out[..4].copy_from_slice(&z[4..8]);
    out[4..8].copy_from_slice(&qdd);
    if held.any_lag {
        // (target - u_a) / tau on the lagged lanes, zero on the others (a lane-wise select).
        for j in 0..3 {
            let d = (held.target[j] - z[8 + j]) * held.inv_tau;
            out[8 + j] = lag_select(held, d, zero);
        }
    }
    out
}

/// Metrics of up to `N` sampled-data samples advanced together (lane `i` holds `group[i]`;
/// the last sample fills unused lanes, whose results are dropped). `None` when a delay line
/// cannot be allocated (the caller then runs the samples alone, which reports it). Always
/// inlined, so that it takes the instruction set of the SIMD build it is called from
/// ([`run_sampled_lanes_best`]).
#[inline(always)]
pub fn run_sampled_lanes<C: Controller, L: Pack<N>, const N: usize>(
    ctrl: &C,
    group: &[LaneSample<'_>],
    opts: &Options,
) -> Option<Vec<Metrics>> {
    let n = group.len();
    debug_assert!((1..=N).contains(&n) && compatible(group) && L::WIDTH == N);
    let lane = |i: usize| &group[i.min(n - 1)];
    let h = opts.dt;
    let first = lane(0).smp;
    let n_per = first.steps_per_period;
    let period = n_per as f64 * h;
    let delay = first.delay;
    let plant: Consts<L> = Consts::lanes(&std::array::from_fn(|i| Consts::new(lane(i).plant)));
    let smp: [&Sampling; N] = std::array::from_fn(|i| lane(i).smp);
    let lag: [bool; N] = std::array::from_fn(|i| smp[i].tau > 0.0);
    let mut held = Held {
        target: [L::splat(0.0); 3],
        lag,
        any_lag: lag.iter().any(|l| *l),
        all_lag: lag.iter().all(|l| *l),
        inv_tau: L::from_fn(|i| if lag[i] { 1.0 / smp[i].tau } else { 0.0 }),
        dists: std::array::from_fn(|i| lane(i).dist),
        any_dist: (0..N).any(|i| lane(i).dist.is_active()),
    };
    let noisy: [bool; N] = std::array::from_fn(|i| smp[i].noisy());
    let any_noisy = noisy.iter().any(|v| *v);
    let seeds: [u64; N] = std::array::from_fn(|i| smp[i].seed);
    let samples: [u64; N] = std::array::from_fn(|i| lane(i).index);
    let mut noise_block = NoiseBlock::new(opts.n_steps / n_per);
    let per_lane = |f: &dyn Fn(&Sampling) -> f64| L::from_fn(|i| f(smp[i]));
    let noise_q: [L; 4] = array_of(|c| per_lane(&|s| s.noise_q[c]));
    let noise_qd: [L; 4] = array_of(|c| per_lane(&|s| s.noise_qd[c]));
    let res_q: [L; 4] = array_of(|c| per_lane(&|s| s.resolution_q[c]));
    let quantised: [[bool; N]; 4] =
        std::array::from_fn(|c| std::array::from_fn(|i| smp[i].resolution_q[c] > 0.0));
    let any_quantised = quantised.iter().flatten().any(|v| *v);
    let difference: [bool; N] = std::array::from_fn(|i| smp[i].difference);
    let any_difference = difference.iter().any(|v| *v);
    let rate = per_lane(&|s| s.rate);
    let (period_l, half_l) = (L::splat(period), L::splat(0.5));
    let limit: [L; 3] = array_of(|c| per_lane(&|s| s.limit[c]));
    let gains: [L; GAIN_LEN] = lane_gains(ctrl, |i| lane(i).gains);

    let zero = L::splat(0.0);
    let mut z: Z<L> = [zero; 11];
    let mut ext = [zero; 4];
    // The commands in flight (the metrics need nothing of their measurements), and whether
    // the one in force is finite (the zero command before the first comes into force).
    // The sampling instants and the delay are the same on every lane: one line of lanes.
    let mut line = DelayLine::new(delay, [zero; 3]).ok()?;
    let mut in_force_finite = [true; N];
    for i in 0..N {
        let x0 = lane(i).x0;
        for (j, v) in x0.iter().enumerate() {
            z[j].lanes_mut()[i] = *v;
        }
        let e = ctrl.initial(x0).ext();
        for c in 0..4 {
            ext[c].lanes_mut()[i] = e[c];
        }
    }
    // The previous instant's measured positions (none before the first instant).
    let mut q_prev: Option<[L; 4]> = None;
    let mut acc = LaneAcc::<L, N>::new(h, opts.settle_band);
    let mut outcome = [Outcome::Completed; N];
    let mut alive = [true; N];
    let finish = |acc: &LaneAcc<L, N>, outcome: &[Outcome; N]| {
        (0..n)
            .map(|i| acc.finish_lane(i, outcome[i]))
            .collect::<Vec<_>>()
    };

    let mut grid_refs = GridRefs::new(ctrl, n_per, false);
    for k in 0..=opts.n_steps {
        if opts.cancelled_at(k) {
            return Some(finish(&acc, &[Outcome::Cancelled { step: k }; N]));
        }
        let t = k as f64 * h;
        // The references of a block of grid times evaluated together at its first point.
        let q_ref = grid_refs.q_ref(ctrl, k, opts);
        let mut park = [false; N];
        if k % n_per == 0 {
            let j = k / n_per;
            let r = grid_refs.law_ref(ctrl, k, opts);
            // The measurement, on all lanes at once: each lane's operations are the scalar
            // loop's, a lane-wise select keeping what a lane's settings leave untouched.
            let mut qm: [L; 4] = [z[0], z[1], z[2], z[3]];
            let mut qdm: [L; 4] = [z[4], z[5], z[6], z[7]];
            if any_noisy {
                let w = noise_block.at(&seeds, &samples, &noisy, noise::ALL_PAIRS, j);
                for c in 0..4 {
                    let (wq, wd) = (L::from_fn(|i| w[i][c]), L::from_fn(|i| w[i][4 + c]));
                    qm[c] = select(&noisy, qm[c] + noise_q[c] * wq, qm[c]);
                    qdm[c] = select(&noisy, qdm[c] + noise_qd[c] * wd, qdm[c]);
                }
            }
            if any_quantised {
                for c in 0..4 {
                    let d = qm[c] / res_q[c];
                    let rounded = res_q[c] * L::from_fn(|i| d.lanes()[i].round_ties_even());
                    qm[c] = select(&quantised[c], rounded, qm[c]);
                }
            }
            if any_difference {
                let differenced: [L; 4] = match &q_prev {
                    None => [zero; 4],
                    Some(p) => array_of(|c| (qm[c] - p[c]) * rate),
                };
                qdm = array_of(|c| select(&difference, differenced[c], qdm[c]));
            }
            q_prev = Some(qm);
            let zz: [L; 12] = array_of(|c| match c {
                0..=3 => qm[c],
                4..=7 => qdm[c - 4],
                _ => ext[c - 8],
            });
            let (s, c) = zz[3].sin_cos();
            let (u, ed) = ctrl.law_with(&gains, &r, &zz, s, c);
            // The extension's double integrators over the period, on all lanes at once.
            let (e, f1, f2, p) = (ext, ed[1], ed[3], period_l);
            ext = [
                e[0] + e[1] * p + half_l * f1 * p * p,
                e[1] + f1 * p,
                e[2] + e[3] * p + half_l * f2 * p * p,
                e[3] + f2 * p,
            ];
            if let Some(cmd) = line.push(u, delay) {
                for (i, f) in in_force_finite.iter_mut().enumerate() {
                    *f = cmd.iter().all(|v| v.lanes()[i].is_finite());
                }
                // The scalar loop's clip, lane by lane; parked lanes keep their zero command.
                for c in 0..3 {
                    let (v, lim) = (cmd[c].lanes(), limit[c].lanes());
                    let clipped = L::from_fn(|i| v[i].clamp(-lim[i], lim[i]));
                    held.target[c] = select(&alive, clipped, held.target[c]);
                }
            }
        }
        // What the metrics take of the point, on all lanes at once.
        let point = LanePoint::at(&[z[0], z[1], z[2], z[3]], &q_ref, applied(&held, &z));
        // Lane by lane only when some lane's point or command is not to be kept.
        let refused = !(point.all_ok() && in_force_finite.iter().all(|f| *f));
        if refused {
            for i in 0..n {
                if !alive[i] {
                    continue;
                }
                // The continuous loop's rule for a kept point, plus a finite command in force.
                if !(point.ok(i) && in_force_finite[i]) {
                    alive[i] = false;
                    outcome[i] = Outcome::Diverged { step: k, t };
                    park[i] = true;
                }
            }
        }
        acc.push_lanes(&point.input());
        if k == opts.n_steps {
            break;
        }
        if refused && !park_lanes(&mut z, &mut held.target, &mut park, &mut alive, n) {
            break;
        }
        let half = 0.5 * h;
        let f = |tt: f64, zz: &Z<L>| deriv(&plant, &held, tt, zz);
        // The three later stages through one copy of the derivative: a loop the compiler does
        // not unroll (its trip count is opaque), so that the step's code fits the instruction
        // cache. Each stage's derivative is carried to the next, and RK4's combination
        // `z + (k1 + (k2 + k3) 2 + k4) h / 6` is formed as the stages come, in that order
        // (`acc` is k1, then k1 + (k2 + k3) 2 once k3 is known): no array of the four
        // derivatives is kept. (Written in place into `z`, as the continuous kernel's
        // `lanes_rk4_update` does, this kernel ran nearly twice as slow; the continuous
        // kernel in this form too: each keeps its own, docs/benchmarks.md.)
        let (two, h6) = (L::splat(2.0), L::splat(h / 6.0));
        let mut acc = f(t, &z);
        let mut k_last = acc;
        let (stage_t, stage_h) = ([t + half, t + half, (k + 1) as f64 * h], [half, half, h]);
        for s in 0..std::hint::black_box(3usize) {
            let k_s = f(stage_t[s], &lanes_axpy(&z, &k_last, stage_h[s]));
            if s == 1 {
                acc = array_of(|j| acc[j] + (k_last[j] + k_s[j]) * two);
            }
            k_last = k_s;
        }
        z = array_of(|j| z[j] + (acc[j] + k_last[j]) * h6);
        let within = lanes_within(&z, opts.state_bound);
        if !within.iter().all(|w| *w) {
            let mut park = [false; N];
            for i in 0..n {
                if alive[i] && !within[i] {
                    alive[i] = false;
                    outcome[i] = Outcome::Diverged {
                        step: k + 1,
                        t: (k + 1) as f64 * h,
                    };
                    park[i] = true;
                }
            }
            if !park_lanes(&mut z, &mut held.target, &mut park, &mut alive, n) {
                break;
            }
        }
    }
    Some(finish(&acc, &outcome))
}

/// Park the flagged lanes on a harmless state (zero state and command) so they cost nothing
/// more and cannot overflow, the lanes past `n` following the last sample out of the run:
/// whether a sample's lane still runs.
#[inline(always)]
fn park_lanes<L: Pack<N>, const N: usize>(
    z: &mut Z<L>,
    target: &mut [L; 3],
    park: &mut [bool; N],
    alive: &mut [bool; N],
    n: usize,
) -> bool {
    // Lanes past `n` mirror the last sample: they follow it.
    for i in n..N {
        park[i] = park[n - 1];
    }
    for i in 0..N {
        if park[i] {
            for v in z.iter_mut() {
                v.lanes_mut()[i] = 0.0;
            }
            for v in target.iter_mut() {
                v.lanes_mut()[i] = 0.0;
            }
        }
    }
    for i in n..N {
        alive[i] &= !park[i];
    }
    alive[..n].iter().any(|a| *a)
}

/// [`run_sampled_lanes`] compiled for AVX2.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn run_sampled_lanes_avx2<C: Controller, L: Pack<N>, const N: usize>(
    ctrl: &C,
    group: &[LaneSample<'_>],
    opts: &Options,
) -> Option<Vec<Metrics>> {
    run_sampled_lanes::<C, L, N>(ctrl, group, opts)
}

/// [`run_sampled_lanes`] compiled for AVX-512F.
///
/// # Safety
/// The CPU must support AVX-512F, AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn run_sampled_lanes_avx512<C: Controller, L: Pack<N>, const N: usize>(
    ctrl: &C,
    group: &[LaneSample<'_>],
    opts: &Options,
) -> Option<Vec<Metrics>> {
    run_sampled_lanes::<C, L, N>(ctrl, group, opts)
}

/// The `N`-lane sampled kernel for the best instruction set this CPU has (AVX-512F only for
/// eight lanes: four fill an AVX2 register).
pub fn run_sampled_lanes_best<C: Controller, L: Pack<N>, const N: usize>(
    ctrl: &C,
    group: &[LaneSample<'_>],
    opts: &Options,
) -> Option<Vec<Metrics>> {
    #[cfg(target_arch = "x86_64")]
    {
        if N > LANES && crate::real::has_avx512f() {
            // SAFETY: the features were just detected on this CPU.
            return unsafe { run_sampled_lanes_avx512::<C, L, N>(ctrl, group, opts) };
        }
        if crate::real::has_avx2_fma() {
            // SAFETY: both features were just detected on this CPU.
            return unsafe { run_sampled_lanes_avx2::<C, L, N>(ctrl, group, opts) };
        }
    }
    run_sampled_lanes::<C, L, N>(ctrl, group, opts)
}
