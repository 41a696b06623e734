//! Many independent closed-loop runs in parallel (rayon), metrics accumulated on the fly.
//!
//! Each sample is computed alone and written to its own index, so results are bitwise
//! identical whatever the thread count or the chunking.
//!
//! A sample may carry sampled-data settings ([`with_sampling`]): it then runs the sampled-data
//! loop ([`run_sampled`]) with the noise stream of its global index; the lanes kernel runs four
//! such samples together ([`crate::sampled::run_sampled_lanes`], bitwise the scalar runs).

use std::sync::{Mutex, PoisonError};

use crate::control::{lanes_within, ControlEval, Controller, LoopState, GAIN_LEN};
use crate::disturbance::{Disturbance, PER_INPUT};
use crate::error::{try_filled, try_vec, Error, Result};
use crate::integrate::{lanes_axpy, lanes_rk4_update};
use crate::metrics::{LaneAcc, LaneInput};
use crate::model::Consts;
use crate::params::Params;
use crate::real::{array_of, Pack, Real, F4, F8, LANES, LANES8};
use crate::sampled::{
    compatible, run_sampled, run_sampled_lanes_best, LaneSample, SampledObserver, Sampling,
    HARDWARE_LEN,
};
use crate::sim::{run, stage_times, Metrics, MetricsAcc, Observer, Options, Outcome, REF_BLOCK};
use crate::workers;

/// Number of disturbance values per sample.
pub const DIST_LEN: usize = 3 * PER_INPUT;

/// Validated per-sample inputs.
#[derive(Clone, Copy, Debug)]
pub struct Sample {
    /// Plant parameters.
    pub plant: Params,
    /// Initial plant state.
    pub x0: [f64; 8],
    /// Input disturbance.
    pub dist: Disturbance,
    /// Sampled-data settings (None: the continuous loop).
    pub sampled: Option<Sampling>,
    /// Global sample index: selects the sample's noise stream in sampled mode.
    pub index: u64,
    /// The law's packed gains for this sample ([`with_gains`]; None: the controller's own).
    pub gains: Option<[f64; GAIN_LEN]>,
}

/// A controller with other (checked) packed gains: the same law, reference and model.
struct Gained<'a, C> {
    ctrl: &'a C,
    gains: [f64; GAIN_LEN],
}

impl<C: Controller> Controller for Gained<'_, C> {
    type State = C::State;
    type Ref = C::Ref;
    const WIDE_LANES: bool = C::WIDE_LANES;
    const WIDE_LANES_AVX2: bool = C::WIDE_LANES_AVX2;
    const WIDE_LANES_AVX2_SAMPLED: bool = C::WIDE_LANES_AVX2_SAMPLED;
    const REF_AHEAD_FOUR: bool = C::REF_AHEAD_FOUR;
    const REF_PIECES: bool = C::REF_PIECES;
    const SINCOS_AHEAD: bool = C::SINCOS_AHEAD;
    crate::forward_controller!(C, ctrl);
    fn gains(&self) -> [f64; GAIN_LEN] {
        self.gains
    }
}

/// The gains of `N` lanes: lane `i` has those of `gains(i)`, or the controller's own.
#[inline(always)]
pub(crate) fn lane_gains<C: Controller, L: Pack<N>, const N: usize>(
    ctrl: &C,
    gains: impl Fn(usize) -> Option<[f64; GAIN_LEN]>,
) -> [L; GAIN_LEN] {
    let own = ctrl.gains();
    let per: [[f64; GAIN_LEN]; N] = std::array::from_fn(|i| gains(i).unwrap_or(own));
    array_of(|j| L::from_fn(|i| per[i][j]))
}

/// Validate arrays of plants `(n, 5)`, initial states `(n, 8)` and disturbances `(n, 18)` (or none),
/// all row-major, into samples.
pub fn samples(plants: &[f64], x0: &[f64], dist: Option<&[f64]>) -> Result<Vec<Sample>> {
    if plants.len() % 5 != 0 {
        return Err(Error::invalid(
            "plant",
            "must have 5 columns (M, m, l, I, K)",
        ));
    }
    let n = plants.len() / 5;
    if n == 0 {
        return Err(Error::invalid("n", "need at least one sample"));
    }
    if x0.len() != 8 * n {
        return Err(Error::invalid("x0", format!("must have shape ({n}, 8)")));
    }
    if let Some(d) = dist {
        if d.len() != DIST_LEN * n {
            return Err(Error::invalid(
                "disturbance",
                format!("must have shape ({n}, {DIST_LEN})"),
            ));
        }
    }
    let mut out = try_vec("plant", n)?;
    for i in 0..n {
        out.push({
            let pr: [f64; 5] = plants[5 * i..5 * i + 5].try_into().expect("5 values");
            let plant = Params::from_array(pr)
                .map_err(|e| Error::invalid("plant", format!("sample {i}: {e}")))?;
            let xi: [f64; 8] = x0[8 * i..8 * i + 8].try_into().expect("8 values");
            if xi.iter().any(|v| !v.is_finite()) {
                return Err(Error::invalid("x0", format!("sample {i} is not finite")));
            }
            let d = match dist {
                Some(d) => Disturbance::from_slice(&d[DIST_LEN * i..DIST_LEN * (i + 1)])
                    .map_err(|e| Error::invalid("disturbance", format!("sample {i}: {e}")))?,
                None => Disturbance::none(),
            };
            Sample {
                plant,
                x0: xi,
                dist: d,
                sampled: None,
                index: i as u64,
                gains: None,
            }
        });
    }
    Ok(out)
}

/// Switch `samples` to the sampled-data loop: sample `i` gets the settings of row `i` of the
/// hardware array `hw` (row-major `(n, HARDWARE_LEN)`, see [`Sampling::from_slice`]) and the
/// global index `first + i`, which keys its noise stream with `seed`.
pub fn with_sampling(
    samples: &mut [Sample],
    hw: &[f64],
    steps_per_period: u64,
    rate: f64,
    delay: u64,
    seed: u64,
    first: u64,
) -> Result<()> {
    let n = samples.len();
    if hw.len() != HARDWARE_LEN * n {
        return Err(Error::invalid(
            "hardware",
            format!("must have shape ({n}, {HARDWARE_LEN})"),
        ));
    }
    for (i, s) in samples.iter_mut().enumerate() {
        let index = first
            .checked_add(i as u64)
            .ok_or_else(|| Error::invalid("first_sample", "sample index overflows 64 bits"))?;
        let row = &hw[HARDWARE_LEN * i..HARDWARE_LEN * (i + 1)];
        let smp = Sampling::from_slice(steps_per_period, rate, delay, row, seed)
            .map_err(|e| Error::invalid(e.field(), format!("sample {index}: {e}")))?;
        s.sampled = Some(smp);
        s.index = index;
    }
    Ok(())
}

/// Give sample `i` the gains of row `i` of `gains` (row-major `(n, width)`, `width` the
/// controller's [`Controller::gain_len`], the leading entries of the packed layout, see
/// [`GAIN_LEN`]), each row checked by the controller's rules; `first` is the global index of
/// the first sample (for the messages).
pub fn with_gains<C: Controller>(
    ctrl: &C,
    samples: &mut [Sample],
    gains: &[f64],
    width: usize,
    first: u64,
) -> Result<()> {
    let n = samples.len();
    let want = ctrl.gain_len();
    if want == 0 {
        // The controller's own message says why it takes none.
        return ctrl.check_gains(&[0.0; GAIN_LEN]);
    }
    if width != want || gains.len() != want * n {
        return Err(Error::invalid(
            "gains",
            format!("must have shape ({n}, {want}), one row per sample"),
        ));
    }
    let mut packed = try_vec("gains", n)?;
    for (i, row) in gains.chunks_exact(want).enumerate() {
        let mut g = [0.0; GAIN_LEN];
        g[..want].copy_from_slice(row);
        ctrl.check_gains(&g).map_err(|e| {
            let msg = e.to_string();
            let msg = msg.strip_prefix("gains: ").unwrap_or(&msg);
            Error::invalid("gains", format!("sample {}: {msg}", first + i as u64))
        })?;
        packed.push(g);
    }
    for (s, g) in samples.iter_mut().zip(packed) {
        s.gains = Some(g);
    }
    Ok(())
}

/// Give sample `i` the noise stream `index[i]` (instead of its global index): samples with the
/// same stream, settings and inputs see the same noise.
pub fn with_noise_index(samples: &mut [Sample], index: &[u64]) -> Result<()> {
    if index.len() != samples.len() {
        return Err(Error::invalid(
            "noise_index",
            format!(
                "must have shape ({},), got ({},)",
                samples.len(),
                index.len()
            ),
        ));
    }
    for (s, &i) in samples.iter_mut().zip(index) {
        s.index = i;
    }
    Ok(())
}

/// Run one sample, continuous or sampled, feeding every grid point to `obs` (the sampled loop
/// fails only when its delay line cannot be allocated).
fn run_sample<C: Controller, O: SampledObserver<C::State>>(
    ctrl: &C,
    s: &Sample,
    opts: &Options,
    obs: &mut O,
) -> Result<Outcome> {
    match s.gains {
        None => run_sample_with(ctrl, s, opts, obs),
        Some(gains) => run_sample_with(&Gained { ctrl, gains }, s, opts, obs),
    }
}

/// [`run_sample`] with `ctrl`'s own gains.
fn run_sample_with<C: Controller, O: SampledObserver<C::State>>(
    ctrl: &C,
    s: &Sample,
    opts: &Options,
    obs: &mut O,
) -> Result<Outcome> {
    match &s.sampled {
        None => Ok(run(ctrl, &s.plant, &s.dist, &s.x0, opts, obs)),
        Some(smp) => run_sampled(ctrl, &s.plant, &s.dist, &s.x0, opts, smp, s.index, obs),
    }
}

/// Metrics of one sample.
pub fn run_one<C: Controller>(ctrl: &C, s: &Sample, opts: &Options) -> Result<Metrics> {
    let mut acc = MetricsAcc::new(opts.dt, opts.settle_band);
    let out = run_sample(ctrl, s, opts, &mut acc)?;
    Ok(acc.finish(out))
}

/// Which integration kernel a batch uses. All give bitwise-identical results.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// One sample at a time.
    Scalar,
    /// The faster lanes kernel for the law on this CPU: [`Kernel::Lanes8`] where it has
    /// AVX-512F and the law asks for it ([`Controller::WIDE_LANES`]) or only AVX2 and the law
    /// asks for that ([`Controller::WIDE_LANES_AVX2`], in sampled-data mode
    /// [`Controller::WIDE_LANES_AVX2_SAMPLED`]), [`Kernel::Lanes4`] otherwise.
    Lanes,
    /// Four samples in SIMD lanes sharing each reference evaluation (AVX2 when the CPU has it,
    /// chosen at run time), in continuous and in sampled-data mode.
    Lanes4,
    /// Eight samples in SIMD lanes (AVX-512F when the CPU has it, else AVX2 or plain code,
    /// chosen at run time).
    Lanes8,
}

impl Kernel {
    /// The kernel [`Kernel::Lanes`] stands for with the law `C` on this CPU, for a batch in
    /// sampled-data mode (`sampled`) or not (the others stand for themselves).
    pub fn resolve<C: Controller>(self, sampled: bool) -> Kernel {
        let avx2_wide = if sampled {
            C::WIDE_LANES_AVX2_SAMPLED
        } else {
            C::WIDE_LANES_AVX2
        };
        match self {
            Kernel::Lanes if C::WIDE_LANES && has_avx512() => Kernel::Lanes8,
            Kernel::Lanes if avx2_wide && has_avx2() => Kernel::Lanes8,
            Kernel::Lanes => Kernel::Lanes4,
            k => k,
        }
    }

    /// Samples per group of the kernel with the law `C` (1 for [`Kernel::Scalar`]), for a
    /// batch in sampled-data mode (`sampled`) or not.
    pub fn width<C: Controller>(self, sampled: bool) -> usize {
        match self.resolve::<C>(sampled) {
            Kernel::Scalar => 1,
            Kernel::Lanes8 => LANES8,
            _ => LANES,
        }
    }
}

/// Whether this CPU runs eight lanes in one register (AVX-512F).
fn has_avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        crate::real::has_avx512f()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Whether this CPU runs the AVX2 builds (eight lanes as two independent four-lane vectors,
/// whose chains of dependent operations the CPU overlaps).
fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        crate::real::has_avx2_fma()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Closed-loop derivative of `N` lanes and the commanded inputs (a function rather than a
/// closure so that it is always inlined into the SIMD build of the caller).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn lane_deriv<C: Controller, L: Pack<N>, const N: usize>(
    ctrl: &C,
    gains: &[L; GAIN_LEN],
    plant: &Consts<L>,
    dists: &[Disturbance; N],
    any_dist: bool,
    t: f64,
    r: &C::Ref,
    z: &[L; 12],
) -> ([L; 12], [L; 3]) {
    let (s, c) = z[3].sin_cos();
    let (u, ext_dot) = ctrl.law_with(gains, r, z, s, c);
    let mut up = u;
    if any_dist {
        for (i, d) in dists.iter().enumerate() {
            let dv = d.eval(t);
            for j in 0..3 {
                up[j].lanes_mut()[i] = u[j].lanes()[i] + dv[j];
            }
        }
    }
    let qdd = plant.accel(
        &[z[0], z[1], z[2], z[3]],
        &[z[4], z[5], z[6], z[7]],
        &up,
        s,
        c,
    );
    let zero = L::splat(0.0);
    let mut zd = [zero; 12];
    zd[..4].copy_from_slice(&z[4..8]);
    zd[4..8].copy_from_slice(&qdd);
    zd[8..].copy_from_slice(&ext_dot);
    (zd, u)
}

/// One group of up to `N` samples advanced together, lane `i` holding `group[i]` (the last
/// sample fills unused lanes, whose results are dropped): the state of the lanes kernel between
/// two steps.
struct LaneGroup<C: Controller, L, const N: usize> {
    /// Samples in the group (lanes past it repeat the last).
    n: usize,
    plant: Consts<L>,
    dists: [Disturbance; N],
    any_dist: bool,
    gains: [L; GAIN_LEN],
    /// Closed-loop state, coordinate-major.
    z: [L; 12],
    acc: LaneAcc<L, N>,
    outcome: [Outcome; N],
    alive: [bool; N],
    _law: std::marker::PhantomData<fn(&C)>,
}

impl<C: Controller, L: Pack<N>, const N: usize> LaneGroup<C, L, N> {
    #[inline(always)]
    fn new(ctrl: &C, group: &[Sample], opts: &Options) -> Self {
        let n = group.len();
        debug_assert!((1..=N).contains(&n) && L::WIDTH == N);
        let lane = |i: usize| &group[i.min(n - 1)];
        let dists: [Disturbance; N] = std::array::from_fn(|i| lane(i).dist);
        let zero = L::splat(0.0);
        let mut z = [zero; 12];
        for i in 0..N {
            let z0 = ctrl.initial(&lane(i).x0);
            for (j, v) in z0.as_slice().iter().enumerate() {
                z[j].lanes_mut()[i] = *v;
            }
        }
        LaneGroup {
            n,
            plant: Consts::lanes(&std::array::from_fn(|i| Consts::new(&lane(i).plant))),
            any_dist: dists.iter().any(Disturbance::is_active),
            dists,
            gains: lane_gains(ctrl, |i| lane(i).gains),
            z,
            acc: LaneAcc::new(opts.dt, opts.settle_band),
            outcome: [Outcome::Completed; N],
            alive: [true; N],
            _law: std::marker::PhantomData,
        }
    }

    /// Whether a lane of a sample still runs.
    #[inline(always)]
    fn running(&self) -> bool {
        self.alive[..self.n].iter().any(|a| *a)
    }

    #[inline(always)]
    fn deriv(&self, ctrl: &C, t: f64, r: &C::Ref, z: &[L; 12]) -> ([L; 12], [L; 3]) {
        lane_deriv(
            ctrl,
            &self.gains,
            &self.plant,
            &self.dists,
            self.any_dist,
            t,
            r,
            z,
        )
    }

    /// RK4 step `k` (from `t_k = k h`) with the references at `t_k`, `t_k + h/2` and
    /// `t_{k+1}`; the grid point at `t_k` goes to the metrics first.
    #[inline(always)]
    fn step(
        &mut self,
        ctrl: &C,
        opts: &Options,
        k: u64,
        r_now: &C::Ref,
        r_mid: &C::Ref,
        r_next: &C::Ref,
    ) {
        let h = opts.dt;
        let half = 0.5 * h;
        let t = k as f64 * h;
        let t_mid = t + half;
        let t_next = (k + 1) as f64 * h;
        let (k1, u) = self.deriv(ctrl, t, r_now, &self.z);
        let point = LanePoint::new::<C>(&self.z, r_now, u);
        let mut park = [false; N];
        point.refuse(&mut self.alive, &mut self.outcome, &mut park, self.n, k, t);
        self.acc.push_lanes(&point.input());
        // The three later stages through one copy of the derivative: a loop the compiler does
        // not unroll (its trip count is opaque), so that the step's code fits the
        // instruction cache.
        let mut ks = [k1; 4];
        let (stage_t, stage_h) = ([t_mid, t_mid, t_next], [half, half, h]);
        for s in 0..std::hint::black_box(3usize) {
            let r = if s < 2 { r_mid } else { r_next };
            ks[s + 1] = self
                .deriv(
                    ctrl,
                    stage_t[s],
                    r,
                    &lanes_axpy(&self.z, &ks[s], stage_h[s]),
                )
                .0;
        }
        // In place: the state is not copied.
        lanes_rk4_update(&mut self.z, [&ks[0], &ks[1], &ks[2], &ks[3]], h);
        let z = &mut self.z;
        let within = lanes_within(&z[..<C::State as LoopState>::DIM], opts.state_bound);
        for i in 0..N {
            let bad = !within[i];
            if self.alive[i] && bad {
                self.alive[i] = false;
                self.outcome[i] = Outcome::Diverged {
                    step: k + 1,
                    t: t_next,
                };
                park[i] = true;
            }
            if park[i] {
                // Park the lane on a harmless state so it costs nothing more.
                for v in z.iter_mut() {
                    v.set_lane(i, 0.0);
                }
            }
        }
    }

    /// The metrics of the group's samples: the last grid point (at `t_n`, reference `r_end`)
    /// taken first when a lane still runs, unless the run was `cancelled` at a step (the lanes
    /// still running then end cancelled there).
    #[inline(always)]
    fn finish(
        mut self,
        ctrl: &C,
        opts: &Options,
        r_end: &C::Ref,
        cancelled: Option<u64>,
    ) -> Vec<Metrics> {
        if let Some(step) = cancelled {
            for (o, a) in self.outcome.iter_mut().zip(self.alive) {
                if a {
                    *o = Outcome::Cancelled { step };
                }
            }
        } else if self.running() {
            let t = opts.n_steps as f64 * opts.dt;
            let (_, u) = self.deriv(ctrl, t, r_end, &self.z);
            let point = LanePoint::new::<C>(&self.z, r_end, u);
            point.refuse(
                &mut self.alive,
                &mut self.outcome,
                &mut [false; N],
                self.n,
                opts.n_steps,
                t,
            );
            self.acc.push_lanes(&point.input());
        }
        (0..self.n)
            .map(|i| self.acc.finish_lane(i, self.outcome[i]))
            .collect()
    }
}

/// Metrics of `samples`, advanced `N` to a group in SIMD lanes (the last group may be
/// short). The reference depends on time only, so every group shares one evaluation of it: the
/// stage times of a block of [`REF_BLOCK`] steps go through [`Controller::reference_block`]
/// once (bitwise [`Controller::reference`] at each time), then each group runs through the
/// block.
#[inline(always)]
fn run_lanes<C: Controller, L: Pack<N>, const N: usize>(
    ctrl: &C,
    samples: &[Sample],
    opts: &Options,
) -> Vec<Metrics> {
    let mut groups: Vec<LaneGroup<C, L, N>> = samples
        .chunks(N)
        .map(|g| LaneGroup::new(ctrl, g, opts))
        .collect();
    let (n, h) = (opts.n_steps, opts.dt);
    let mut r_now = ctrl.reference(0.0);
    let mut ts = [0.0; 2 * REF_BLOCK];
    let mut refs = [r_now; 2 * REF_BLOCK];
    let mut cancelled = None;
    let mut k0 = 0;
    'blocks: while k0 < n && groups.iter().any(LaneGroup::running) {
        let m = (n - k0).min(REF_BLOCK as u64) as usize;
        stage_times(&mut ts, k0, m, h);
        ctrl.reference_block(&ts[..2 * m], &mut refs[..2 * m]);
        for g in groups.iter_mut() {
            for j in 0..m {
                if !g.running() {
                    break;
                }
                let k = k0 + j as u64;
                if opts.cancelled_at(k) {
                    cancelled = Some(k);
                    break 'blocks;
                }
                let prev = if j == 0 { &r_now } else { &refs[2 * j - 1] };
                g.step(ctrl, opts, k, prev, &refs[2 * j], &refs[2 * j + 1]);
            }
        }
        r_now = refs[2 * m - 1];
        k0 += m as u64;
    }
    groups
        .into_iter()
        .flat_map(|g| g.finish(ctrl, opts, &r_now, cancelled))
        .collect()
}

/// What the metrics take of one grid point of `N` lanes, computed on all lanes at once with
/// the scalar kernel's operations in the scalar kernel's order ([`MetricsAcc::push`],
/// [`crate::sim::point_ok`]), so that both kernels agree bitwise.
pub(crate) struct LanePoint<L> {
    /// Inputs (F1, F2, T).
    u: [L; 3],
    /// |e|^2, the squared flat-output error.
    e2: L,
    /// theta2 - theta2*, the last entry of the error.
    e_theta2: L,
    /// |u|^2.
    u2: L,
    /// Deflection theta2 - theta.
    phi: L,
    /// The desired theta is finite (the rest of the reference enters `e2`).
    ref_ok: bool,
}

impl<L: Real> LanePoint<L> {
    #[inline(always)]
    fn new<C: Controller>(z: &[L; 12], r: &C::Ref, u: [L; 3]) -> Self {
        Self::at(&[z[0], z[1], z[2], z[3]], &C::q_ref(r), u)
    }

    /// The point of coordinates `q`, desired `qr` and inputs `u`.
    #[inline(always)]
    pub(crate) fn at(q: &[L; 4], qr: &nalgebra::Vector4<f64>, u: [L; 3]) -> Self {
        let e = [
            q[0] - L::splat(qr[0]),
            q[1] - L::splat(qr[1]),
            q[3] - L::splat(qr[3]),
        ];
        LanePoint {
            e2: e[0] * e[0] + e[1] * e[1] + e[2] * e[2],
            e_theta2: e[2],
            u2: u[0] * u[0] + u[1] * u[1] + u[2] * u[2],
            phi: q[3] - q[2],
            u,
            ref_ok: qr[2].abs() <= f64::MAX,
        }
    }

    /// Whether lane `i`'s point may be kept ([`crate::sim::point_ok`]).
    #[inline(always)]
    pub(crate) fn ok(&self, i: usize) -> bool {
        const MAX: f64 = f64::MAX;
        self.ref_ok
            && self.e2.lane(i) <= MAX
            && self.u2.lane(i) <= MAX
            && self.phi.lane(i).abs() <= MAX
    }

    /// Whether every lane's point may be kept: [`Self::ok`] of all lanes at once, without a
    /// branch per lane.
    #[inline(always)]
    pub(crate) fn all_ok<const N: usize>(&self) -> bool
    where
        L: Pack<N>,
    {
        const MAX: f64 = f64::MAX;
        let (e2, u2, phi) = (self.e2.lanes(), self.u2.lanes(), self.phi.lanes());
        let mut ok = self.ref_ok;
        for i in 0..N {
            ok &= (e2[i] <= MAX) & (u2[i] <= MAX) & (phi[i].abs() <= MAX);
        }
        ok
    }

    /// What the metrics take of the point, on every lane.
    #[inline(always)]
    pub(crate) fn input(&self) -> LaneInput<L> {
        LaneInput {
            e2: self.e2,
            e_theta2: self.e_theta2,
            u: self.u,
            u2: self.u2,
            phi: self.phi,
        }
    }

    /// Mark the live lanes whose point may not be kept as diverged at grid point `k` (time
    /// `t`), as the scalar kernel does, and flag them for parking.
    #[inline(always)]
    fn refuse<const N: usize>(
        &self,
        alive: &mut [bool; N],
        outcome: &mut [Outcome; N],
        park: &mut [bool; N],
        n: usize,
        k: u64,
        t: f64,
    ) where
        L: Pack<N>,
    {
        if self.all_ok() {
            return;
        }
        for i in 0..n {
            let ok = self.ok(i);
            if alive[i] && !ok {
                alive[i] = false;
                outcome[i] = Outcome::Diverged { step: k, t };
                park[i] = true;
            }
        }
    }
}

/// [`run_lanes`] compiled for AVX2.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn run_lanes_avx2<C: Controller, L: Pack<N>, const N: usize>(
    ctrl: &C,
    group: &[Sample],
    opts: &Options,
) -> Vec<Metrics> {
    run_lanes::<C, L, N>(ctrl, group, opts)
}

/// [`run_lanes`] compiled for AVX-512F.
///
/// # Safety
/// The CPU must support AVX-512F, AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn run_lanes_avx512<C: Controller, L: Pack<N>, const N: usize>(
    ctrl: &C,
    group: &[Sample],
    opts: &Options,
) -> Vec<Metrics> {
    run_lanes::<C, L, N>(ctrl, group, opts)
}

/// The `N`-lane kernel for the best instruction set this CPU has (AVX-512F only for eight
/// lanes: four fill an AVX2 register).
fn run_lanes_best<C: Controller, L: Pack<N>, const N: usize>(
    ctrl: &C,
    group: &[Sample],
    opts: &Options,
) -> Vec<Metrics> {
    #[cfg(target_arch = "x86_64")]
    {
        if N > LANES && crate::real::has_avx512f() {
            // SAFETY: the features were just detected on this CPU.
            return unsafe { run_lanes_avx512::<C, L, N>(ctrl, group, opts) };
        }
        if crate::real::has_avx2_fma() {
            // SAFETY: both features were just detected on this CPU.
            return unsafe { run_lanes_avx2::<C, L, N>(ctrl, group, opts) };
        }
    }
    run_lanes::<C, L, N>(ctrl, group, opts)
}

/// [`workers::map`] of the runs of a batch, or the calling thread itself when one thread is
/// asked for and the runs look for interruptions by themselves ([`Options::poll`]): then no
/// worker is handed the work and waited on (a worker's idle core also starts slower).
fn map_runs<T, F, P>(opts: &Options, threads: usize, n: usize, f: F, poll: P) -> Result<Vec<T>>
where
    T: Send + Sync,
    F: Fn(usize) -> T + Sync,
    P: FnMut() -> bool,
{
    if threads == 1 && opts.poll.is_some() {
        return workers::map_here(n, f);
    }
    workers::map(threads, n, f, poll)
}

/// Most groups of lanes that share one evaluation of the reference (one work item).
pub const MAX_SHARED_GROUPS: usize = 16;

/// Metrics of every sample, computed on up to `threads` workers of the shared pool.
pub fn run_batch<C: Controller>(
    ctrl: &C,
    samples: &[Sample],
    opts: &Options,
    threads: usize,
    kernel: Kernel,
) -> Result<Vec<Metrics>> {
    run_batch_polled(ctrl, samples, opts, threads, kernel, || true)
}

/// [`run_batch`], calling `poll` every [`workers::POLL_INTERVAL`] while it waits (see
/// [`workers::map`]; `false` stops it with [`Error::Cancelled`]).
pub fn run_batch_polled<C: Controller, P: FnMut() -> bool>(
    ctrl: &C,
    samples: &[Sample],
    opts: &Options,
    threads: usize,
    kernel: Kernel,
    poll: P,
) -> Result<Vec<Metrics>> {
    // A batch with sampled-data samples groups them by the sampled mode's width.
    let sampled = samples.iter().any(|x| x.sampled.is_some());
    let kernel = kernel.resolve::<C>(sampled);
    let width = kernel.width::<C>(sampled);
    let wide = kernel == Kernel::Lanes8;
    let scalar = |s: &[Sample]| -> Result<Vec<Metrics>> {
        s.iter().map(|x| run_one(ctrl, x, opts)).collect()
    };
    // One group of sampled-data samples. They share the sampling instants and the delay line;
    // a group that mixes modes or timings, or whose delay lines cannot be allocated, runs
    // alone.
    let sampled_group = |s: &[Sample]| -> Result<Vec<Metrics>> {
        let lanes: Option<Vec<LaneSample<'_>>> = s
            .iter()
            .map(|x| {
                x.sampled.as_ref().map(|smp| LaneSample {
                    plant: &x.plant,
                    x0: &x.x0,
                    dist: &x.dist,
                    smp,
                    index: x.index,
                    gains: x.gains,
                })
            })
            .collect();
        let run = |l: &[LaneSample<'_>]| {
            if wide {
                run_sampled_lanes_best::<C, F8, LANES8>(ctrl, l, opts)
            } else {
                run_sampled_lanes_best::<C, F4, LANES>(ctrl, l, opts)
            }
        };
        match lanes.filter(|l| compatible(l)) {
            Some(l) => run(&l).map_or_else(|| scalar(s), Ok),
            None => scalar(s),
        }
    };
    // A run of whole groups (the last may be short).
    let work = |s: &[Sample]| -> Result<Vec<Metrics>> {
        // A lone sample gains nothing from lanes (the unused lanes would still be computed).
        if kernel == Kernel::Scalar || s.len() < 2 {
            return scalar(s);
        }
        if s.iter().all(|x| x.sampled.is_none()) {
            // The groups share each reference evaluation; a lone last sample runs alone.
            let (lanes, lone) = s.split_at(if s.len() % width == 1 {
                s.len() - 1
            } else {
                s.len()
            });
            let mut out = if wide {
                run_lanes_best::<C, F8, LANES8>(ctrl, lanes, opts)
            } else {
                run_lanes_best::<C, F4, LANES>(ctrl, lanes, opts)
            };
            out.extend(scalar(lone)?);
            return Ok(out);
        }
        let mut out = Vec::with_capacity(s.len());
        for g in s.chunks(width) {
            out.extend(if g.len() < 2 {
                scalar(g)?
            } else {
                sampled_group(g)?
            });
        }
        Ok(out)
    };
    // Work items of several groups (fewer reference evaluations), at least two per thread
    // (balance), at most [`MAX_SHARED_GROUPS`].
    let groups = samples.len().div_ceil(width);
    let per_item = groups
        .div_ceil(2 * threads.max(1))
        .clamp(1, MAX_SHARED_GROUPS);
    let item = width * per_item;
    let per_group = map_runs(
        opts,
        threads,
        samples.len().div_ceil(item),
        |g| work(&samples[g * item..((g + 1) * item).min(samples.len())]),
        poll,
    )?;
    let mut out = try_vec("metrics", samples.len())?;
    for g in per_group {
        out.extend_from_slice(&g?);
    }
    Ok(out)
}

/// Decimated trajectories of a batch, row-major: `q[(i * n_rec + r) * 4 + j]` is coordinate
/// `j` of sample `i` at record `r` (time `r * every * dt`). Entries after a sample diverged
/// are NaN.
#[derive(Clone, Debug, Default)]
pub struct BatchRecord {
    /// Records per sample.
    pub n_rec: usize,
    /// q, (n, n_rec, 4).
    pub q: Vec<f64>,
    /// qd, (n, n_rec, 4).
    pub qd: Vec<f64>,
    /// u, (n, n_rec, 3).
    pub u: Vec<f64>,
    /// The controller's desired q, (n_rec, 4) (the same for every sample).
    pub q_ref: Vec<f64>,
}

/// One sample's (q, qd) and u output slices.
type SampleSlices<'a> = ((&'a mut [f64], &'a mut [f64]), &'a mut [f64]);

/// Metrics on every step plus every `every`-th point of one sample into its own slices.
struct SampleRecorder<'a> {
    acc: MetricsAcc,
    every: u64,
    q: &'a mut [f64],
    qd: &'a mut [f64],
    u: &'a mut [f64],
}

impl<S: LoopState> Observer<S> for SampleRecorder<'_> {
    // Always inlined, as `Recorder::observe`: called once per step.
    #[inline(always)]
    fn observe(&mut self, k: u64, t: f64, z: &S, ev: &ControlEval) {
        Observer::<S>::observe(&mut self.acc, k, t, z, ev);
        if k % self.every != 0 {
            return;
        }
        let r = (k / self.every) as usize;
        self.q[4 * r..4 * r + 4].copy_from_slice(z.q().as_slice());
        self.qd[4 * r..4 * r + 4].copy_from_slice(z.qd().as_slice());
        self.u[3 * r..3 * r + 3].copy_from_slice(ev.u.as_slice());
    }
}

impl<S: LoopState> SampledObserver<S> for SampleRecorder<'_> {}

/// Largest number of recorded values one batch may hold (about 2 GB).
pub const MAX_RECORD_VALUES: u64 = 250_000_000;

/// Like [`run_batch`], also keeping every `every`-th point of each trajectory.
pub fn run_batch_record<C: Controller>(
    ctrl: &C,
    samples: &[Sample],
    opts: &Options,
    threads: usize,
    every: u64,
) -> Result<(Vec<Metrics>, BatchRecord)> {
    run_batch_record_polled(ctrl, samples, opts, threads, every, || true)
}

/// [`run_batch_record`] with a `poll` function, as [`run_batch_polled`].
pub fn run_batch_record_polled<C: Controller, P: FnMut() -> bool>(
    ctrl: &C,
    samples: &[Sample],
    opts: &Options,
    threads: usize,
    every: u64,
    poll: P,
) -> Result<(Vec<Metrics>, BatchRecord)> {
    if threads == 0 {
        return Err(Error::invalid("threads", "must be >= 1"));
    }
    if every == 0 {
        return Err(Error::invalid("record_every", "must be >= 1"));
    }
    let n_rec = opts.n_steps / every + 1;
    let n = samples.len() as u64;
    if n.saturating_mul(n_rec).saturating_mul(11) > MAX_RECORD_VALUES {
        return Err(Error::invalid(
            "record_every",
            format!(
                "{n} samples x {n_rec} records would exceed {MAX_RECORD_VALUES} values; \
                 raise record_every or record fewer samples"
            ),
        ));
    }
    let n_rec = n_rec as usize;
    let len = samples.len() * n_rec;
    // Allocated up front and fallibly: a refused allocation is an error, not an abort.
    let mut rec = BatchRecord {
        n_rec,
        q: try_filled("q", len * 4, f64::NAN)?,
        qd: try_filled("qdot", len * 4, f64::NAN)?,
        u: try_filled("u", len * 3, f64::NAN)?,
        q_ref: try_filled("q_ref", n_rec * 4, f64::NAN)?,
    };
    let metrics: Vec<Metrics> = {
        // One sample's output slices, each behind its own (uncontended) lock.
        let mut items: Vec<Mutex<SampleSlices<'_>>> = try_vec("q", samples.len())?;
        items.extend(
            rec.q
                .chunks_mut(4 * n_rec)
                .zip(rec.qd.chunks_mut(4 * n_rec))
                .zip(rec.u.chunks_mut(3 * n_rec))
                .map(Mutex::new),
        );
        let one = |i: usize| {
            let mut slices = items[i].lock().unwrap_or_else(PoisonError::into_inner);
            let ((q, qd), u) = &mut *slices;
            let mut obs = SampleRecorder {
                acc: MetricsAcc::new(opts.dt, opts.settle_band),
                every,
                q,
                qd,
                u,
            };
            let out = run_sample(ctrl, &samples[i], opts, &mut obs)?;
            Ok(obs.acc.finish(out))
        };
        let all: Vec<Result<Metrics>> = map_runs(opts, threads, samples.len(), one, poll)?;
        all.into_iter().collect::<Result<Vec<_>>>()?
    };
    // The reference depends on time only: the same grid times as the runs, k * dt.
    for (r, row) in rec.q_ref.chunks_mut(4).enumerate() {
        let t = (r as u64 * every) as f64 * opts.dt;
        row.copy_from_slice(C::q_ref(&ctrl.reference(t)).as_slice());
    }
    Ok((metrics, rec))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::Passivity;
    use crate::disturbance::PER_INPUT;
    use crate::trajectory::Trajectory;

    /// The metrics' exact bits, for bitwise comparisons.
    fn bits(m: &[Metrics]) -> Vec<[u64; Metrics::COUNT]> {
        m.iter().map(|x| x.to_array().map(f64::to_bits)).collect()
    }

    #[test]
    fn threads_do_not_change_results() {
        let p = Params::default();
        let c = Passivity::new(
            p,
            Trajectory::constant([0.5, 0.5, 0.7]),
            [1.0; 4],
            [10.0, 10.0, 2.0],
        )
        .unwrap();
        let n = 7;
        let mut plants = Vec::new();
        let mut x0 = Vec::new();
        for i in 0..n {
            let f = 1.0 + 0.05 * i as f64;
            plants.extend_from_slice(&[5.0 * f, 0.5, 0.4 / f, 0.2, 2.0 * f]);
            x0.extend_from_slice(&[0.4, 0.4 + 0.01 * i as f64, 0.6, 0.6, 0.0, 0.0, 0.0, 0.0]);
        }
        let s = samples(&plants, &x0, None).unwrap();
        let opts = Options::new(1e-2, 300, 1e6).unwrap();
        let a = run_batch(&c, &s, &opts, 1, Kernel::Scalar).unwrap();
        let b = run_batch(&c, &s, &opts, 2, Kernel::Scalar).unwrap();
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(
                x.to_array().map(f64::to_bits),
                y.to_array().map(f64::to_bits)
            );
        }
        assert!(a[0].rms_error != a[6].rms_error);
    }

    #[test]
    fn lanes_kernel_is_bitwise_identical_to_scalar() {
        use crate::control::Flatness;
        use crate::trajectory::rest_to_rest_tour;
        let p = Params::default();
        let traj = rest_to_rest_tour(&[[0.5, 0.5, 0.3], [1.0, 0.8, 1.2]], &[0.2, 1.5]).unwrap();
        let pbc = Passivity::new(p, traj.clone(), [1.0; 4], [10.0, 10.0, 2.0]).unwrap();
        let fl =
            Flatness::new(p, traj, [[16.0, 32.0, 24.0, 8.0]; 3], [0.1, 0.0, -0.1, 0.0]).unwrap();
        let n = 7;
        let (mut plants, mut x0, mut dist) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..n {
            let f = 1.0 + 0.07 * i as f64;
            // Sample 5 has an absurd initial rate and diverges; the others must not notice.
            let w = if i == 5 { 1e7 } else { 0.1 * i as f64 };
            plants.extend_from_slice(&[5.0 * f, 0.5, 0.4 / f, 0.2, 2.0 * f]);
            x0.extend_from_slice(&[0.4, 0.4, 0.6, 0.6 - 0.02 * i as f64, 0.0, 0.0, 0.0, w]);
            let mut d = [0.0; DIST_LEN];
            d[0] = 0.05 * i as f64;
            d[PER_INPUT + 1] = 0.2;
            d[PER_INPUT + 2] = 1.0;
            d[2 * PER_INPUT + 3] = 0.01;
            d[2 * PER_INPUT + 4] = 3.0;
            dist.extend_from_slice(&d);
        }
        let s = samples(&plants, &x0, Some(&dist)).unwrap();
        let opts = Options::new(2e-3, 1000, 1e6).unwrap();
        let a = run_batch(&pbc, &s, &opts, 1, Kernel::Scalar).unwrap();
        let b = run_batch(&pbc, &s, &opts, 2, Kernel::Lanes).unwrap();
        assert_eq!(bits(&a), bits(&b));
        assert!(a[5].diverged && !a[4].diverged && !a[6].diverged);
        let a = run_batch(&fl, &s, &opts, 1, Kernel::Scalar).unwrap();
        for k in 1..=n {
            let b = run_batch(&fl, &s[..k], &opts, 1, Kernel::Lanes).unwrap();
            assert_eq!(bits(&a[..k]), bits(&b));
        }
    }

    #[test]
    fn recorded_batch_matches_metrics_and_single_runs() {
        use crate::sim::Recorder;
        use crate::trajectory::rest_to_rest_tour;
        let p = Params::default();
        let traj = rest_to_rest_tour(&[[0.5, 0.5, 0.3], [1.0, 0.8, 1.2]], &[0.2, 1.5]).unwrap();
        let c = Passivity::new(p, traj, [1.0; 4], [10.0, 10.0, 2.0]).unwrap();
        let plants: Vec<f64> = (0..3)
            .flat_map(|i| [5.0 + i as f64, 0.5, 0.4, 0.2, 2.0])
            .collect();
        let mut x0: Vec<f64> = (0..3)
            .flat_map(|i| [0.4, 0.4, 0.6, 0.6, 0.0, 0.0, 0.0, 0.1 * i as f64])
            .collect();
        x0[8 + 7] = 1e7; // sample 1 diverges
        let s = samples(&plants, &x0, None).unwrap();
        let opts = Options::new(2e-3, 1000, 1e6).unwrap();
        let (m, rec) = run_batch_record(&c, &s, &opts, 2, 10).unwrap();
        let plain = run_batch(&c, &s, &opts, 1, Kernel::Scalar).unwrap();
        for (a, b) in m.iter().zip(&plain) {
            assert_eq!(
                a.to_array().map(f64::to_bits),
                b.to_array().map(f64::to_bits)
            );
        }
        assert_eq!(rec.n_rec, 101);
        // Sample 2 against a single recorded run.
        let mut one = Recorder::new(&opts, 10, false).unwrap();
        run(&c, &s[2].plant, &s[2].dist, &s[2].x0, &opts, &mut one);
        assert_eq!(&rec.q[2 * 101 * 4..3 * 101 * 4], &one.q[..]);
        assert_eq!(&rec.u[2 * 101 * 3..3 * 101 * 3], &one.u[..]);
        assert_eq!(&rec.q_ref[..], &one.q_ref[..]);
        // The diverged sample keeps its finite prefix, NaN after.
        assert!(rec.q[101 * 4].is_finite());
        assert!(rec.q[2 * 101 * 4 - 1].is_nan());
        assert!(m[1].diverged);
    }

    /// Positive feedback on xB: F1 = gain * xB_dot, so xB_dot grows like exp(gain t / M) and
    /// every moving sample overflows sooner or later; nothing stops it but finiteness when the
    /// bound is infinite.
    struct Runaway(Params, f64);
    impl Controller for Runaway {
        type State = nalgebra::SVector<f64, 8>;
        type Ref = ();
        fn params(&self) -> &Params {
            &self.0
        }
        fn initial(&self, x0: &[f64; 8]) -> Self::State {
            Self::State::from_column_slice(x0)
        }
        fn reference(&self, _t: f64) {}
        fn q_ref(_r: &()) -> nalgebra::Vector4<f64> {
            nalgebra::Vector4::zeros()
        }
        fn law_with<T: Real>(
            &self,
            _g: &[T; GAIN_LEN],
            _r: &(),
            z: &[T; 12],
            _s: T,
            _c: T,
        ) -> ([T; 3], [T; 4]) {
            let zero = T::splat(0.0);
            ([z[4] * T::splat(self.1), zero, zero], [zero; 4])
        }
    }

    #[test]
    fn non_finite_is_divergence_whatever_the_bound_in_both_kernels() {
        let p = Params::default();
        let c = Runaway(p, 20000.0);
        // Initial xB rates from 0 (never moves) to 1e150 (|u|^2 overflows at once).
        let rates = [0.0, 1e-300, 1e-20, 1.0, 1e100, 1e150, 1e300];
        let plants: Vec<f64> = rates.iter().flat_map(|_| p.to_array()).collect();
        let x0: Vec<f64> = rates
            .iter()
            .flat_map(|&v| [0.0, 0.0, 0.0, 0.0, v, 0.0, 0.0, 0.0])
            .collect();
        let s = samples(&plants, &x0, None).unwrap();
        let opts = Options::new(1e-3, 2000, f64::INFINITY).unwrap();
        let a = run_batch(&c, &s, &opts, 1, Kernel::Scalar).unwrap();
        let b = run_batch(&c, &s, &opts, 2, Kernel::Lanes).unwrap();
        assert_eq!(bits(&a), bits(&b));
        assert!(!a[0].diverged && a[0].effort_l2 == 0.0);
        for m in &a[1..] {
            assert!(m.diverged, "{m:?}");
            assert!(m.rms_error.is_nan() && m.t_diverged.is_finite());
        }
        // Larger initial rates overflow no later; the largest ones at the first grid point.
        let t: Vec<f64> = a[1..].iter().map(|m| m.t_diverged).collect();
        assert!(t.windows(2).all(|w| w[0] >= w[1]), "{t:?}");
        assert_eq!(a[6].t_diverged, 0.0);
        // Every kept grid point is finite in every recorded array.
        let (m, rec) = run_batch_record(&c, &s, &opts, 2, 1).unwrap();
        assert_eq!(bits(&m), bits(&a));
        for (i, mi) in m.iter().enumerate() {
            let kept = if mi.diverged {
                (mi.t_diverged / opts.dt).round() as usize
            } else {
                rec.n_rec
            };
            let row =
                |v: &[f64], w: usize| v[i * rec.n_rec * w..(i * rec.n_rec + kept) * w].to_vec();
            for v in [row(&rec.q, 4), row(&rec.qd, 4), row(&rec.u, 3)] {
                assert!(v.iter().all(|x| x.is_finite()), "sample {i}");
            }
            let u = &rec.u[(i * rec.n_rec + kept) * 3..(i + 1) * rec.n_rec * 3];
            assert!(u.iter().all(|x| x.is_nan()), "sample {i} after divergence");
        }
    }

    #[test]
    fn sampled_batch_matches_single_runs_whatever_threads_and_chunks() {
        use crate::sampled::IoRecorder;
        use crate::sim::Recorder;
        use crate::trajectory::rest_to_rest_tour;
        let p = Params::default();
        let traj = rest_to_rest_tour(&[[0.5, 0.5, 0.3], [1.0, 0.8, 1.2]], &[0.2, 1.5]).unwrap();
        let c = Passivity::new(p, traj, [1.0; 4], [10.0, 10.0, 2.0]).unwrap();
        let n = 6;
        let plants: Vec<f64> = (0..n).flat_map(|_| p.to_array()).collect();
        let x0: Vec<f64> = (0..n)
            .flat_map(|_| [0.4, 0.4, 0.6, 0.6, 0.0, 0.0, 0.0, 0.0])
            .collect();
        let mut hw = Vec::new();
        for i in 0..n {
            let mut row = [0.0; HARDWARE_LEN];
            row[..4].copy_from_slice(&[1e-3 * (1 + i) as f64; 4]);
            row[13..16].copy_from_slice(&[2.0 + i as f64, 2.0, 0.5]);
            row[16] = 0.01;
            hw.extend_from_slice(&row);
        }
        let opts = Options::new(1e-3, 500, 1e6).unwrap();
        let mut all = samples(&plants, &x0, None).unwrap();
        with_sampling(&mut all, &hw, 10, 100.0, 1, 7, 0).unwrap();
        let a = run_batch(&c, &all, &opts, 1, Kernel::Lanes).unwrap();
        let b = run_batch(&c, &all, &opts, 2, Kernel::Scalar).unwrap();
        assert_eq!(bits(&a), bits(&b));
        // Samples 3.. run as a chunk of their own, keyed by their global index.
        let mut tail = samples(&plants[15..], &x0[24..], None).unwrap();
        with_sampling(&mut tail, &hw[3 * HARDWARE_LEN..], 10, 100.0, 1, 7, 3).unwrap();
        let t = run_batch(&c, &tail, &opts, 2, Kernel::Lanes).unwrap();
        assert_eq!(bits(&a[3..]), bits(&t));
        // With local indices the noise differs.
        let mut local = samples(&plants[15..], &x0[24..], None).unwrap();
        with_sampling(&mut local, &hw[3 * HARDWARE_LEN..], 10, 100.0, 1, 7, 0).unwrap();
        let l = run_batch(&c, &local, &opts, 1, Kernel::Scalar).unwrap();
        assert_ne!(bits(&a[3..]), bits(&l));
        // Each sample is the single sampled run of its own settings and stream.
        let (m, rec) = run_batch_record(&c, &all, &opts, 2, 5).unwrap();
        assert_eq!(bits(&m), bits(&a));
        for (i, s) in all.iter().enumerate() {
            let mut one = IoRecorder::new(&opts, 5, false).unwrap();
            let smp = s.sampled.unwrap();
            run_sampled(&c, &p, &s.dist, &s.x0, &opts, &smp, i as u64, &mut one).unwrap();
            let r: &Recorder = &one.rec;
            let w = rec.n_rec;
            assert_eq!(&rec.q[i * w * 4..(i + 1) * w * 4], &r.q[..]);
            assert_eq!(&rec.u[i * w * 3..(i + 1) * w * 3], &r.u[..]);
            let lim = [2.0 + i as f64, 2.0, 0.5];
            for row in rec.u[i * w * 3..(i + 1) * w * 3].chunks(3) {
                assert!((0..3).all(|j| row[j].abs() <= lim[j]));
            }
        }
        // A bad row names its field and the global sample.
        let mut bad = hw.clone();
        bad[2 * HARDWARE_LEN + 14] = 0.0;
        let e = with_sampling(&mut all, &bad, 10, 100.0, 1, 7, 40).unwrap_err();
        assert_eq!(e.field(), "limit");
        assert!(e.to_string().contains("sample 42"), "{e}");
    }

    #[test]
    fn sampled_lanes_are_bitwise_the_scalar_runs() {
        use crate::control::Flatness;
        use crate::trajectory::rest_to_rest_tour;
        let p = Params::default();
        let traj = rest_to_rest_tour(&[[0.5, 0.5, 0.3], [1.0, 0.8, 1.2]], &[0.2, 1.5]).unwrap();
        let pbc = Passivity::new(p, traj.clone(), [1.0; 4], [10.0, 10.0, 2.0]).unwrap();
        let fl =
            Flatness::new(p, traj, [[16.0, 32.0, 24.0, 8.0]; 3], [0.1, 0.0, -0.1, 0.0]).unwrap();
        let n = 7;
        let (mut plants, mut x0, mut dist, mut hw) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for i in 0..n {
            let f = 1.0 + 0.07 * i as f64;
            // Sample 5 has an absurd initial rate and diverges; the others must not notice.
            let w = if i == 5 { 1e7 } else { 0.1 * i as f64 };
            plants.extend_from_slice(&[5.0 * f, 0.5, 0.4 / f, 0.2, 2.0 * f]);
            x0.extend_from_slice(&[0.4, 0.4, 0.6, 0.6 - 0.02 * i as f64, 0.0, 0.0, 0.0, w]);
            let mut d = [0.0; DIST_LEN];
            if i % 2 == 0 {
                d[0] = 0.05 * i as f64;
                d[2 * PER_INPUT + 3] = 0.01;
                d[2 * PER_INPUT + 4] = 3.0;
            }
            dist.extend_from_slice(&d);
            // Mixed hardware: noise, quantisation, differencing, limits, a lag on some lanes.
            let mut row = [0.0; HARDWARE_LEN];
            row[..4].copy_from_slice(&[2e-4 * i as f64; 4]);
            row[8..12].copy_from_slice(&[if i % 3 == 0 { 1e-4 } else { 0.0 }; 4]);
            row[12] = if i % 2 == 1 { 1.0 } else { 0.0 };
            row[13..16].copy_from_slice(&[3.0, 2.0 + i as f64, 0.4]);
            row[16] = if i % 3 == 1 { 0.01 } else { 0.0 };
            hw.extend_from_slice(&row);
        }
        let mut s = samples(&plants, &x0, Some(&dist)).unwrap();
        with_sampling(&mut s, &hw, 5, 200.0, 1, 11, 100).unwrap();
        let opts = Options::new(1e-3, 1500, 1e6).unwrap();
        let a = run_batch(&pbc, &s, &opts, 1, Kernel::Scalar).unwrap();
        let b = run_batch(&pbc, &s, &opts, 2, Kernel::Lanes).unwrap();
        assert_eq!(bits(&a), bits(&b));
        assert!(a[5].diverged && !a[4].diverged && !a[6].diverged);
        let a = run_batch(&fl, &s, &opts, 1, Kernel::Scalar).unwrap();
        for k in 1..=n {
            let b = run_batch(&fl, &s[..k], &opts, 1, Kernel::Lanes).unwrap();
            assert_eq!(bits(&a[..k]), bits(&b), "first {k}");
        }
        // A group mixing timings runs alone, with the same results.
        let mut t = s.clone();
        with_sampling(&mut t[3..], &hw[3 * HARDWARE_LEN..], 10, 100.0, 0, 11, 103).unwrap();
        let a = run_batch(&fl, &t, &opts, 1, Kernel::Scalar).unwrap();
        let b = run_batch(&fl, &t, &opts, 1, Kernel::Lanes).unwrap();
        assert_eq!(bits(&a), bits(&b));
    }

    /// Seven samples with distinct plants, initial states and disturbances, and sampled-data
    /// settings with noise, lags and limits for the sampled variant.
    fn mixed_samples(sampled: bool) -> Vec<Sample> {
        let n = 7;
        let (mut plants, mut x0, mut dist, mut hw) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for i in 0..n {
            let f = 1.0 + 0.07 * i as f64;
            plants.extend_from_slice(&[5.0 * f, 0.5, 0.4 / f, 0.2, 2.0 * f]);
            x0.extend_from_slice(&[0.4, 0.4, 0.6, 0.6 - 0.02 * i as f64, 0.0, 0.0, 0.0, 0.1]);
            let mut d = [0.0; DIST_LEN];
            d[0] = 0.05 * i as f64;
            d[2 * PER_INPUT + 3] = 0.01;
            d[2 * PER_INPUT + 4] = 3.0;
            dist.extend_from_slice(&d);
            let mut row = [0.0; HARDWARE_LEN];
            row[..4].copy_from_slice(&[2e-4 * (1 + i) as f64; 4]);
            row[4..8].copy_from_slice(&[1e-3; 4]);
            row[13..16].copy_from_slice(&[3.0, 2.0 + i as f64, 0.4]);
            row[16] = if i % 3 == 1 { 0.01 } else { 0.0 };
            hw.extend_from_slice(&row);
        }
        let mut s = samples(&plants, &x0, Some(&dist)).unwrap();
        if sampled {
            with_sampling(&mut s, &hw, 5, 200.0, 1, 11, 0).unwrap();
        }
        s
    }

    #[test]
    fn per_sample_gains_are_the_runs_of_controllers_built_with_them() {
        use crate::control::Flatness;
        use crate::trajectory::rest_to_rest_tour;
        let p = Params::default();
        let traj = rest_to_rest_tour(&[[0.5, 0.5, 0.3], [1.0, 0.8, 1.2]], &[0.2, 1.5]).unwrap();
        let opts = Options::new(1e-3, 1200, 1e6).unwrap();
        let pbc = Passivity::new(p, traj.clone(), [1.0; 4], [10.0, 10.0, 2.0]).unwrap();
        let fl = Flatness::new(p, traj.clone(), [[16.0, 32.0, 24.0, 8.0]; 3], [0.0; 4]).unwrap();
        let n = 7;
        let lam = |i: usize| [1.0 + 0.3 * i as f64, 2.0, 1.5, 0.5 + 0.1 * i as f64];
        let kv = |i: usize| [10.0 + i as f64, 8.0, 2.0 - 0.2 * i as f64];
        // (s + a)^4 with a = 2 + 0.25 i on the first output.
        let beta = |i: usize| {
            let a = 2.0 + 0.25 * i as f64;
            let first = [a.powi(4), 4.0 * a.powi(3), 6.0 * a * a, 4.0 * a];
            [first, [16.0, 32.0, 24.0, 8.0], [81.0, 108.0, 54.0, 12.0]]
        };
        let pbc_rows: Vec<f64> = (0..n)
            .flat_map(|i| [lam(i).to_vec(), kv(i).to_vec()].concat())
            .collect();
        let fl_rows: Vec<f64> = (0..n).flat_map(|i| beta(i).concat()).collect();
        for sampled in [false, true] {
            let base = mixed_samples(sampled);
            // Sample 3 keeps the controller's own gains.
            let mut s = base.clone();
            with_gains(&pbc, &mut s, &pbc_rows, 7, 0).unwrap();
            s[3].gains = None;
            let single: Vec<Metrics> = (0..n)
                .map(|i| {
                    let (l, k) = if i == 3 {
                        ([1.0; 4], [10.0, 10.0, 2.0])
                    } else {
                        (lam(i), kv(i))
                    };
                    let c = Passivity::new(p, traj.clone(), l, k).unwrap();
                    run_one(&c, &base[i], &opts).unwrap()
                })
                .collect();
            for (threads, kernel) in [(1, Kernel::Scalar), (2, Kernel::Lanes), (1, Kernel::Lanes)] {
                let b = run_batch(&pbc, &s, &opts, threads, kernel).unwrap();
                assert_eq!(bits(&single), bits(&b), "pbc sampled={sampled} {kernel:?}");
            }
            let (m, _) = run_batch_record(&pbc, &s, &opts, 2, 7).unwrap();
            assert_eq!(bits(&single), bits(&m), "pbc recorded sampled={sampled}");
            assert_ne!(single[0].rms_error, single[1].rms_error);

            let mut s = base.clone();
            with_gains(&fl, &mut s, &fl_rows, 12, 0).unwrap();
            let single: Vec<Metrics> = (0..n)
                .map(|i| {
                    let c = Flatness::new(p, traj.clone(), beta(i), [0.0; 4]).unwrap();
                    run_one(&c, &base[i], &opts).unwrap()
                })
                .collect();
            for k in 1..=n {
                let b = run_batch(&fl, &s[..k], &opts, 1, Kernel::Lanes).unwrap();
                assert_eq!(
                    bits(&single[..k]),
                    bits(&b),
                    "flatness sampled={sampled} first {k}"
                );
            }
            let (m, rec) = run_batch_record(&fl, &s, &opts, 2, 7).unwrap();
            assert_eq!(
                bits(&single),
                bits(&m),
                "flatness recorded sampled={sampled}"
            );
            // The recorded trajectory is that of the controller built with the gains.
            let c = Flatness::new(p, traj.clone(), beta(5), [0.0; 4]).unwrap();
            let (_, one) = run_batch_record(&c, &base[5..6], &opts, 1, 7).unwrap();
            let w = rec.n_rec * 4;
            assert_eq!(&rec.q[5 * w..6 * w], &one.q[..]);
        }
    }

    #[test]
    fn bad_gains_name_the_sample() {
        use crate::control::Flatness;
        let p = Params::default();
        let tr = Trajectory::constant([0.5, 0.5, 0.7]);
        let pbc = Passivity::new(p, tr.clone(), [1.0; 4], [10.0, 10.0, 2.0]).unwrap();
        let fl = Flatness::new(p, tr, [[16.0, 32.0, 24.0, 8.0]; 3], [0.0; 4]).unwrap();
        let mut s = mixed_samples(false);
        let mut rows: Vec<f64> = (0..7)
            .flat_map(|_| [1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0])
            .collect();
        rows[3 * 7 + 5] = -1.0;
        let e = with_gains(&pbc, &mut s, &rows, 7, 10).unwrap_err();
        assert_eq!(e.field(), "gains");
        assert!(
            e.to_string().contains("sample 13") && e.to_string().contains("kv"),
            "{e}"
        );
        assert!(s.iter().all(|x| x.gains.is_none()), "nothing half-applied");
        rows[3 * 7 + 5] = f64::NAN;
        assert!(with_gains(&pbc, &mut s, &rows, 7, 0).is_err());
        rows[3 * 7 + 5] = 2.0;
        rows[6 * 7] = 0.0;
        let e = with_gains(&pbc, &mut s, &rows, 7, 0).unwrap_err();
        assert!(
            e.to_string().contains("sample 6") && e.to_string().contains("lam"),
            "{e}"
        );
        // The wrong width for the controller.
        assert_eq!(
            with_gains(&fl, &mut s, &rows, 7, 0).unwrap_err().field(),
            "gains"
        );
        assert_eq!(
            with_gains(&pbc, &mut s, &rows[..42], 7, 0)
                .unwrap_err()
                .field(),
            "gains"
        );
        let mut beta: Vec<f64> = (0..7)
            .flat_map(|_| [16.0, 32.0, 24.0, 8.0].repeat(3))
            .collect();
        beta[2 * 12 + 4..2 * 12 + 8].copy_from_slice(&[1.0; 4]);
        let e = with_gains(&fl, &mut s, &beta, 12, 0).unwrap_err();
        assert!(
            e.to_string().contains("sample 2") && e.to_string().contains("Hurwitz"),
            "{e}"
        );
        // A law without gains refuses them.
        let e = with_gains(&Runaway(p, 1.0), &mut s, &rows, 7, 0).unwrap_err();
        assert_eq!(e.field(), "gains");
    }

    #[test]
    fn samples_with_the_same_noise_stream_see_the_same_noise() {
        let p = Params::default();
        let tr = Trajectory::constant([0.5, 0.5, 0.7]);
        let c = Passivity::new(p, tr, [1.0; 4], [10.0, 10.0, 2.0]).unwrap();
        let plants: Vec<f64> = (0..5).flat_map(|_| p.to_array()).collect();
        let x0: Vec<f64> = (0..5)
            .flat_map(|_| [0.4, 0.4, 0.6, 0.6, 0.0, 0.0, 0.0, 0.0])
            .collect();
        let mut row = [0.0; HARDWARE_LEN];
        row[..8].copy_from_slice(&[1e-3; 8]);
        row[13..16].copy_from_slice(&[f64::INFINITY; 3]);
        let hw: Vec<f64> = (0..5).flat_map(|_| row).collect();
        let opts = Options::new(1e-3, 400, 1e6).unwrap();
        let mut s = samples(&plants, &x0, None).unwrap();
        with_sampling(&mut s, &hw, 4, 250.0, 0, 3, 0).unwrap();
        let own = run_batch(&c, &s, &opts, 1, Kernel::Scalar).unwrap();
        with_noise_index(&mut s, &[2, 0, 2, 9, 2]).unwrap();
        for kernel in [Kernel::Scalar, Kernel::Lanes] {
            let m = run_batch(&c, &s, &opts, 2, kernel).unwrap();
            assert_eq!(bits(&m[0..1]), bits(&own[2..3]));
            assert_eq!(bits(&m[2..3]), bits(&own[2..3]));
            assert_eq!(bits(&m[4..5]), bits(&own[2..3]));
            assert_eq!(bits(&m[1..2]), bits(&own[0..1]));
            assert_ne!(bits(&m[3..4]), bits(&own[3..4]));
        }
        let e = with_noise_index(&mut s, &[0; 4]).unwrap_err();
        assert_eq!(e.field(), "noise_index");
    }

    #[test]
    fn rejects_bad_samples() {
        assert_eq!(
            samples(&[1.0; 4], &[0.0; 8], None).unwrap_err().field(),
            "plant"
        );
        assert_eq!(
            samples(&[1.0, 1.0, -1.0, 1.0, 1.0], &[0.0; 8], None)
                .unwrap_err()
                .field(),
            "plant"
        );
        assert_eq!(
            samples(&[1.0; 5], &[0.0; 7], None).unwrap_err().field(),
            "x0"
        );
        assert_eq!(samples(&[], &[], None).unwrap_err().field(), "n");
    }
}

#[cfg(test)]
#[path = "batch_kernels_test.rs"]
mod kernels_test;
