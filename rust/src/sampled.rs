//! Sampled-data closed loop: the law once per control period on the measured state, its
//! command held (zero-order hold), delayed by whole periods, clipped and lagged by the actuator;
//! the plant integrated by RK4 at `dt` between switches (which fall on the grid, so the hold is
//! integrated exactly). Semantics: `docs/sampled_data.md`.

use nalgebra::{Vector3, Vector4};

use crate::control::{within, ControlEval, Controller, LoopState};
use crate::disturbance::Disturbance;
use crate::error::{Error, Result};
use crate::model::Consts;
use crate::noise;
use crate::params::Params;
use crate::pool;
use crate::real::sin_cos;
use crate::sim::{point_ok, MetricsAcc, Observer, Options, Outcome, Recorder, REF_BLOCK};

mod lanes;
pub use lanes::{compatible, run_sampled_lanes, run_sampled_lanes_best, LaneSample};

/// Number of values in [`Sampling::from_slice`]'s hardware array.
pub const HARDWARE_LEN: usize = 17;

/// Validated sampled-data settings for one run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sampling {
    /// RK4 steps per control period (>= 1).
    pub steps_per_period: u64,
    /// Control rate f [Hz] (the period is `steps_per_period * dt`; f is used for differencing).
    pub rate: f64,
    /// Delay in whole periods.
    pub delay: usize,
    /// Position noise standard deviations [m, m, rad, rad].
    pub noise_q: [f64; 4],
    /// Rate noise standard deviations [m/s, m/s, rad/s, rad/s].
    pub noise_qd: [f64; 4],
    /// Quantisation steps of the positions (0: exact).
    pub resolution_q: [f64; 4],
    /// Rates by backward difference of the measured positions.
    pub difference: bool,
    /// Saturation of (F1, F2, T), > 0 (inf: none).
    pub limit: [f64; 3],
    /// First-order lag [s], >= 0 (0: none).
    pub tau: f64,
    /// Noise seed.
    pub seed: u64,
}

impl Sampling {
    /// Build from `steps_per_period`, `rate`, `delay` and the hardware array
    /// `[noise_q (4), noise_qdot (4), resolution_q (4), difference (0/1), limit (3), tau]`.
    pub fn from_slice(
        steps_per_period: u64,
        rate: f64,
        delay: u64,
        hw: &[f64],
        seed: u64,
    ) -> Result<Self> {
        if hw.len() != HARDWARE_LEN {
            return Err(Error::invalid(
                "sensor",
                format!("expected {HARDWARE_LEN} hardware values, got {}", hw.len()),
            ));
        }
        if steps_per_period == 0 {
            return Err(Error::invalid("control_rate", "needs >= 1 step per period"));
        }
        if !(rate.is_finite() && rate > 0.0) {
            return Err(Error::invalid(
                "control_rate",
                format!("must be finite and > 0, got {rate}"),
            ));
        }
        let four = |o: usize| -> [f64; 4] { [hw[o], hw[o + 1], hw[o + 2], hw[o + 3]] };
        let check = |field: &'static str, v: &[f64]| -> Result<()> {
            if v.iter().all(|x| x.is_finite() && *x >= 0.0) {
                Ok(())
            } else {
                Err(Error::invalid(
                    field,
                    format!("must be finite and >= 0, got {v:?}"),
                ))
            }
        };
        let (noise_q, noise_qd, resolution_q) = (four(0), four(4), four(8));
        check("noise_q", &noise_q)?;
        check("noise_qdot", &noise_qd)?;
        check("resolution_q", &resolution_q)?;
        let difference = match hw[12] {
            0.0 => false,
            1.0 => true,
            v => {
                return Err(Error::invalid(
                    "velocity",
                    format!("expected 0 (measured) or 1 (difference), got {v}"),
                ))
            }
        };
        let limit = [hw[13], hw[14], hw[15]];
        if !limit.iter().all(|v| !v.is_nan() && *v > 0.0) {
            return Err(Error::invalid(
                "limit",
                format!("must be > 0, got {limit:?}"),
            ));
        }
        let tau = hw[16];
        if !(tau.is_finite() && tau >= 0.0) {
            return Err(Error::invalid(
                "time_constant",
                format!("must be finite and >= 0, got {tau}"),
            ));
        }
        let delay = usize::try_from(delay)
            .ok()
            .filter(|d| *d <= 1 << 20)
            .ok_or_else(|| Error::invalid("control_delay", format!("too large: {delay}")))?;
        Ok(Sampling {
            steps_per_period,
            rate,
            delay,
            noise_q,
            noise_qd,
            resolution_q,
            difference,
            limit,
            tau,
            seed,
        })
    }

    fn noisy(&self) -> bool {
        self.noise_q.iter().chain(&self.noise_qd).any(|v| *v != 0.0)
    }

    /// The noise standard deviations in the channel order of [`noise::normals`].
    fn sigma(&self) -> [f64; noise::CHANNELS] {
        let (q, qd) = (self.noise_q, self.noise_qd);
        [q[0], q[1], q[2], q[3], qd[0], qd[1], qd[2], qd[3]]
    }
}

/// The sensor noise of one period, drawing only the normals that a non-zero standard deviation
/// uses.
///
/// A channel of zero deviation would add `0 * w`, a zero whose sign is that of `w`: it leaves
/// every value unchanged except a zero (`-0 + 0 = +0`). So the normals of a skipped pair are
/// drawn after all, in full, in the rare period where one of its channels reads exactly zero
/// ([`NoiseAdder::needs_all`]): the sums are bitwise those of adding all eight terms.
#[derive(Clone, Copy, Debug)]
struct NoiseAdder {
    sigma: [f64; noise::CHANNELS],
    pairs: u8,
    seed: u64,
    sample: u64,
}

impl NoiseAdder {
    /// The noise of `smp` for the stream of sample `sample`.
    fn new(smp: &Sampling, sample: u64) -> Self {
        let sigma = smp.sigma();
        NoiseAdder {
            sigma,
            pairs: noise::pairs_needed(&sigma),
            seed: smp.seed,
            sample,
        }
    }

    /// The normals of period `j`: those of the pairs drawn, or all of them.
    #[inline(always)]
    fn normals(&self, j: u64, all: bool) -> [f64; noise::CHANNELS] {
        let pairs = if all { noise::ALL_PAIRS } else { self.pairs };
        noise::normals_of(self.seed, self.sample, j, pairs)
    }

    /// Whether pair `i` is drawn.
    #[inline(always)]
    fn draws(&self, i: usize) -> bool {
        self.pairs & (1 << i) != 0
    }

    /// Whether the measurement `v = [q, qd]` has a zero on a channel whose pair is not drawn.
    #[inline(always)]
    fn needs_all(&self, v: &[f64; noise::CHANNELS]) -> bool {
        (0..noise::CHANNELS).any(|i| !self.draws(i / 2) && v[i] == 0.0)
    }

    /// `v += sigma w`, channel by channel.
    #[inline(always)]
    fn add(&self, w: &[f64; noise::CHANNELS], v: &mut [f64; noise::CHANNELS]) {
        for i in 0..noise::CHANNELS {
            v[i] += self.sigma[i] * w[i];
        }
    }
}

/// The normals of the next sampling instant, drawn during the step before it, a pair after
/// each RK4 stage: the generator does not depend on the state, so the core overlaps it with
/// the stages' chain of dependent operations instead of running it on that chain. Where every
/// grid point is a sampling instant: measured faster there than [`NoiseBlock`]'s draws at once,
/// slower with several steps per period.
struct NoiseAhead {
    words: [u64; noise::CHANNELS],
    z: [f64; noise::CHANNELS],
    active: bool,
}

impl NoiseAhead {
    /// Start the draw for `period` (a no-op unless `active`).
    #[inline(always)]
    fn start(noise: &NoiseAdder, active: bool, period: u64, z: [f64; noise::CHANNELS]) -> Self {
        let words = if active {
            noise::words_of(noise.seed, noise.sample, period, noise.pairs)
        } else {
            [0; noise::CHANNELS]
        };
        // Without a draw the normals stay those of the period in force.
        let z = if active { [0.0; noise::CHANNELS] } else { z };
        NoiseAhead { words, z, active }
    }

    /// Draw pair `i` if it is used.
    #[inline(always)]
    fn pair(&mut self, noise: &NoiseAdder, i: usize) {
        if self.active && noise.draws(i) {
            noise::draw_pair(&self.words, i, &mut self.z);
        }
    }
}

/// The normals of the coming sampling instants of `N` streams (one sample's, or the lanes' of
/// a batch group), `noise::MAX_STREAMS / N` periods at a time at the first instant of each
/// block ([`noise::normals_sorted_into`]: their sines and cosines in order of angle, which
/// keeps the platform's `sincos` predicted, the better the longer the block), only the pairs
/// asked for. Bitwise [`NoiseAdder::normals`]'s. With several steps per period (measured
/// faster there than [`NoiseAhead`]).
struct NoiseBlock {
    z: [[f64; noise::CHANNELS]; noise::MAX_STREAMS],
    scratch: noise::SortScratch,
    /// The run's last period.
    last: u64,
}

impl NoiseBlock {
    fn new(last: u64) -> Self {
        NoiseBlock {
            z: [[0.0; noise::CHANNELS]; noise::MAX_STREAMS],
            scratch: noise::SortScratch::default(),
            last,
        }
    }

    /// The normals of period `j` of the streams `(seeds[i], samples[i])`, row `i` for stream
    /// `i`, the periods asked for in order from 0: the pairs set in `pairs` where `draw[i]`
    /// (a stream not drawn keeps stale rows, to be left unused), zeros in the other pairs.
    #[inline(always)]
    fn at<const N: usize>(
        &mut self,
        seeds: &[u64; N],
        samples: &[u64; N],
        draw: &[bool; N],
        pairs: u8,
        j: u64,
    ) -> &[[f64; noise::CHANNELS]] {
        let per_block = noise::MAX_STREAMS / N;
        let b = (j % per_block as u64) as usize;
        if b == 0 {
            // Stream `s` of the block is stream `s % N` at the block's period `s / N`.
            let streams = per_block * N;
            let period_of = |s: usize| j + (s / N) as u64;
            let s_seeds: [u64; noise::MAX_STREAMS] = std::array::from_fn(|s| seeds[s % N]);
            let s_samples: [u64; noise::MAX_STREAMS] = std::array::from_fn(|s| samples[s % N]);
            let s_periods: [u64; noise::MAX_STREAMS] = std::array::from_fn(period_of);
            let last = self.last;
            let s_draw: [bool; noise::MAX_STREAMS] =
                std::array::from_fn(|s| draw[s % N] && period_of(s) <= last);
            noise::normals_sorted_into(
                &s_seeds[..streams],
                &s_samples[..streams],
                &s_periods[..streams],
                &s_draw[..streams],
                pairs,
                &mut self.z,
                &mut self.scratch,
            );
        }
        &self.z[b * N..(b + 1) * N]
    }
}

/// What one sampling instant produced: the command and what it was computed from.
#[derive(Clone, Copy, Debug)]
struct Command {
    u: [f64; 3],
    q_meas: [f64; 4],
    qd_meas: [f64; 4],
    ext: Vector4<f64>,
}

/// A fixed-size ring of commands in flight (the delay line): `delay` slots, none without delay.
/// What travels is a [`Command`] in the scalar loop; in the lanes kernel, which records
/// nothing of the measurement, the three inputs of all its lanes as lane vectors.
struct DelayLine<T> {
    buf: Vec<T>,
    head: usize,
    len: usize,
}

impl<T: Copy> DelayLine<T> {
    fn new(delay: usize, fill: T) -> Result<Self> {
        let mut buf = Vec::new();
        buf.try_reserve_exact(delay)
            .map_err(|_| Error::invalid("control_delay", "cannot allocate the delay line"))?;
        buf.resize(delay, fill);
        Ok(DelayLine {
            buf,
            head: 0,
            len: 0,
        })
    }

    /// Push the newest command; returns the one that now comes into force, if any: the
    /// command pushed `delay` pushes earlier (`delay` is the one the line was made with).
    #[inline(always)]
    fn push(&mut self, c: T, delay: usize) -> Option<T> {
        debug_assert_eq!(delay, self.buf.len());
        if self.len < delay {
            let mut tail = self.head + self.len;
            if tail >= delay {
                tail -= delay;
            }
            self.buf[tail] = c;
            self.len += 1;
            None
        } else if delay == 0 {
            Some(c)
        } else {
            // Full: the oldest leaves from the head and the newest takes its slot.
            let out = std::mem::replace(&mut self.buf[self.head], c);
            self.head += 1;
            if self.head == delay {
                self.head = 0;
            }
            Some(out)
        }
    }
}

/// The references of a sampled loop's grid points, in order from grid point 0: at each its
/// desired q ([`GridRefs::q_ref`]) and, at a sampling instant, the law's whole reference
/// ([`GridRefs::law_ref`]). Where every grid point is a sampling instant (one step per period)
/// the whole references of a block of [`REF_BLOCK`] points are evaluated at its first point
/// ([`Controller::reference_block`]; with `per_point`, each at its point instead), and the
/// desired q read from them; otherwise only the desired q of a block of points
/// ([`Controller::q_ref_block`]: the law's whole reference at points where the law does not
/// run was all but wasted), and the whole reference at each sampling instant. Bitwise the same
/// references either way.
struct GridRefs<R> {
    /// Every grid point a sampling instant.
    every_point: bool,
    /// With `every_point`, the whole reference at each point rather than in blocks.
    per_point: bool,
    /// The block's grid times [s].
    ts: [f64; REF_BLOCK],
    refs: [R; REF_BLOCK],
    q: [Vector4<f64>; REF_BLOCK],
}

impl<R: Copy> GridRefs<R> {
    /// For a loop of `steps_per_period` steps per control period; `per_point` as the field.
    fn new<C: Controller<Ref = R>>(ctrl: &C, steps_per_period: u64, per_point: bool) -> Self {
        GridRefs {
            every_point: steps_per_period == 1,
            per_point,
            ts: [0.0; REF_BLOCK],
            refs: [ctrl.reference(0.0); REF_BLOCK],
            q: [Vector4::zeros(); REF_BLOCK],
        }
    }

    /// The desired q at grid point `k` (time `k dt`), the points asked for in order from 0: at
    /// the first point of each block the block's references are evaluated.
    #[inline(always)]
    fn q_ref<C: Controller<Ref = R>>(&mut self, ctrl: &C, k: u64, opts: &Options) -> Vector4<f64> {
        let j = (k % REF_BLOCK as u64) as usize;
        if self.every_point && self.per_point {
            self.refs[j] = ctrl.reference(k as f64 * opts.dt);
        } else if j == 0 {
            let m = (opts.n_steps + 1 - k).min(REF_BLOCK as u64) as usize;
            for (i, t) in self.ts[..m].iter_mut().enumerate() {
                *t = (k + i as u64) as f64 * opts.dt;
            }
            if self.every_point {
                ctrl.reference_block(&self.ts[..m], &mut self.refs[..m]);
            } else {
                ctrl.q_ref_block(&self.ts[..m], &mut self.q[..m]);
            }
        }
        if self.every_point {
            C::q_ref(&self.refs[j])
        } else {
            self.q[j]
        }
    }

    /// The law's whole reference at grid point `k`, a sampling instant, once
    /// [`GridRefs::q_ref`] has been asked for `k`.
    #[inline(always)]
    fn law_ref<C: Controller<Ref = R>>(&self, ctrl: &C, k: u64, opts: &Options) -> R {
        if self.every_point {
            self.refs[(k % REF_BLOCK as u64) as usize]
        } else {
            ctrl.reference(k as f64 * opts.dt)
        }
    }
}

/// Receives, besides the grid points, the command in force and its measurement.
pub trait SampledObserver<S: LoopState>: Observer<S> {
    /// Called when a command comes into force (at the first grid point, and then where the
    /// delay line releases one: at most once per control period), before [`Observer::observe`]
    /// at that grid point: the values hold at every grid point until the next call. `ext` is
    /// the extension's state it was computed with (zeros without one), which the grid points
    /// carry as theirs. Nothing by default (an observer of the grid points only).
    #[inline]
    fn observe_io(
        &mut self,
        _u_cmd: &[f64; 3],
        _q_meas: &[f64; 4],
        _qd_meas: &[f64; 4],
        _ext: &[f64; 4],
    ) {
    }
}

/// The command in force and the measurement it was computed from.
type Io = ([f64; 3], [f64; 4], [f64; 4]);

/// Records every `every`-th grid point like [`Recorder`], plus the command in force and its
/// measurement there.
///
/// Each recorded point's row of the command in force goes straight into the output arrays as
/// the point is recorded, beside the state's. (The command changes at most once per control
/// period, and its rows were once written a period at a time when the next came into force:
/// the PBC's 100 Hz `simulate` measured 1.3-1.7 % slower that way, its loop alone 3-4 %, the
/// burst of 110 values once per period dearer than 11 at every point.)
#[derive(Debug)]
pub struct IoRecorder {
    /// The state, input and reference records.
    pub rec: Recorder,
    u_cmd: Vec<f64>,
    q_meas: Vec<f64>,
    qd_meas: Vec<f64>,
    /// The command in force since the last call of `observe_io`.
    io: Io,
    /// Every command and extension state that came into force so far was finite.
    io_finite: bool,
}

impl IoRecorder {
    /// A recorder for `opts.n_steps` steps keeping every `every`-th point (allocated up front
    /// and fallibly, from the buffers of [`crate::pool`]).
    pub fn new(opts: &Options, every: u64, has_ext: bool) -> Result<Self> {
        let rec = Recorder::new(opts, every, has_ext)?;
        // Recorder::new has checked `every` and the record count against the caps.
        let n = (opts.n_steps / every + 1) as usize;
        Ok(IoRecorder {
            rec,
            u_cmd: pool::take("u_cmd", 3 * n)?,
            q_meas: pool::take("q_meas", 4 * n)?,
            qd_meas: pool::take("qdot_meas", 4 * n)?,
            io: ([0.0; 3], [0.0; 4], [0.0; 4]),
            io_finite: true,
        })
    }

    /// Whether every recorded value is finite. The loop keeps only points whose state, applied
    /// input, reference and command are finite; the measurements and the extension's state in
    /// force are vouched for here (`true`: every one that came into force was finite, so
    /// nothing recorded can hold a non-finite value; `false`: one was not, whether or not a
    /// recorded point holds it).
    pub fn io_finite(&self) -> bool {
        self.io_finite
    }

    /// The commands in force and their measurements at the recorded points, row-major
    /// `(n, 3)`, `(n, 4)` and `(n, 4)` with `n = rec.len()`: `(u_cmd, q_meas, qdot_meas)`.
    pub fn take_io(&mut self) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        (
            std::mem::take(&mut self.u_cmd),
            std::mem::take(&mut self.q_meas),
            std::mem::take(&mut self.qd_meas),
        )
    }
}

impl<S: LoopState> Observer<S> for IoRecorder {
    // Always inlined, as `Recorder::observe`: called once per step.
    #[inline(always)]
    fn observe(&mut self, k: u64, t: f64, z: &S, ev: &ControlEval) {
        let before = self.rec.len();
        self.rec.observe(k, t, z, ev);
        if self.rec.len() != before {
            // This point was recorded: the command in force there, and its measurement.
            let (u, q, qd) = &self.io;
            self.u_cmd.extend_from_slice(u);
            self.q_meas.extend_from_slice(q);
            self.qd_meas.extend_from_slice(qd);
        }
    }
}

impl<S: LoopState> SampledObserver<S> for IoRecorder {
    #[inline(always)]
    fn observe_io(
        &mut self,
        u_cmd: &[f64; 3],
        q_meas: &[f64; 4],
        qd_meas: &[f64; 4],
        ext: &[f64; 4],
    ) {
        self.io = (*u_cmd, *q_meas, *qd_meas);
        let all = u_cmd.iter().chain(q_meas).chain(qd_meas).chain(ext);
        self.io_finite &= all.fold(true, |ok, v| ok & v.is_finite());
    }
}

impl<S: LoopState> SampledObserver<S> for MetricsAcc {}

#[inline(always)]
fn clip(u: &[f64; 3], limit: &[f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| u[i].clamp(-limit[i], limit[i]))
}

/// Plant derivative `(qd, qdd)` of `x = [q, qd]` with the input `u` (the held command, or the
/// lagged input), the disturbance added.
#[inline(always)]
fn plant_deriv(
    plant: &Consts<f64>,
    dist: &Disturbance,
    t: f64,
    x: &[f64; 8],
    mut u: [f64; 3],
) -> [f64; 8] {
    let q = [x[0], x[1], x[2], x[3]];
    let qd = [x[4], x[5], x[6], x[7]];
    if dist.is_active() {
        let d = dist.eval(t);
        for i in 0..3 {
            u[i] += d[i];
        }
    }
    let (s, c) = sin_cos(q[3]);
    let qdd = plant.accel(&q, &qd, &u, s, c);
    [qd[0], qd[1], qd[2], qd[3], qdd[0], qdd[1], qdd[2], qdd[3]]
}

/// The lag's derivative `(target - u_a) / tau`, with `k = 1 / tau`.
#[inline(always)]
fn lag_deriv(target: &[f64; 3], ua: &[f64; 3], k: f64) -> [f64; 3] {
    std::array::from_fn(|i| (target[i] - ua[i]) * k)
}

/// `z + d * a`, entry by entry.
#[inline(always)]
fn stage<const N: usize>(z: &[f64; N], d: &[f64; N], a: f64) -> [f64; N] {
    std::array::from_fn(|i| z[i] + d[i] * a)
}

/// RK4's combination `z + (k1 + (k2 + k3) 2 + k4) h6`, entry by entry.
#[inline(always)]
fn combine<const N: usize>(z: &[f64; N], k: [&[f64; N]; 4], h6: f64) -> [f64; N] {
    std::array::from_fn(|i| z[i] + (k[0][i] + (k[1][i] + k[2][i]) * 2.0 + k[3][i]) * h6)
}

/// Integrate the sampled-data loop from `x0`, feeding every grid point to `obs`.
///
/// `sample` selects the noise stream (the Monte-Carlo sample index; 0 for one run). The
/// observer sees at grid point `k` the plant state with the extension of the command in force,
/// and a [`ControlEval`] whose `u` is the input the plant receives (after delay, limit and lag,
/// without the disturbance) and whose `q_ref` is the controller's desired q at `t_k`.
///
/// On x86-64 CPUs with AVX2 the loop runs in a build compiled for it (chosen at run time, the
/// same IEEE operations in the same order).
#[allow(clippy::too_many_arguments)]
pub fn run_sampled<C: Controller, O: SampledObserver<C::State>>(
    ctrl: &C,
    plant: &Params,
    dist: &Disturbance,
    x0: &[f64; 8],
    opts: &Options,
    smp: &Sampling,
    sample: u64,
    obs: &mut O,
) -> Result<Outcome> {
    #[cfg(target_arch = "x86_64")]
    {
        if crate::real::has_avx2_fma() && std::is_x86_feature_detected!("bmi2") {
            // SAFETY: the three features were just detected on this CPU.
            return unsafe { run_sampled_avx2(ctrl, plant, dist, x0, opts, smp, sample, obs) };
        }
    }
    run_sampled_any(ctrl, plant, dist, x0, opts, smp, sample, obs)
}

/// [`run_sampled_impl`] with or without the actuator lag's states, and with one step per period
/// or several (each loop without the other's way of drawing the noise, whose mere presence in
/// the loop measured a few per cent dearer).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn run_sampled_any<C: Controller, O: SampledObserver<C::State>>(
    ctrl: &C,
    plant: &Params,
    dist: &Disturbance,
    x0: &[f64; 8],
    opts: &Options,
    smp: &Sampling,
    sample: u64,
    obs: &mut O,
) -> Result<Outcome> {
    // Direct calls, each inlined here (into the AVX2 build's body too).
    match (smp.tau > 0.0, smp.steps_per_period == 1) {
        (true, true) => {
            run_sampled_impl::<C, O, true, true>(ctrl, plant, dist, x0, opts, smp, sample, obs)
        }
        (true, false) => {
            run_sampled_impl::<C, O, true, false>(ctrl, plant, dist, x0, opts, smp, sample, obs)
        }
        (false, true) => {
            run_sampled_impl::<C, O, false, true>(ctrl, plant, dist, x0, opts, smp, sample, obs)
        }
        (false, false) => {
            run_sampled_impl::<C, O, false, false>(ctrl, plant, dist, x0, opts, smp, sample, obs)
        }
    }
}

/// [`run_sampled_impl`] compiled for AVX2 (and BMI2, whose flag-free 64-bit multiply serves the
/// noise generator).
///
/// # Safety
/// The CPU must support AVX2, FMA and BMI2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi2")]
#[allow(clippy::too_many_arguments)]
unsafe fn run_sampled_avx2<C: Controller, O: SampledObserver<C::State>>(
    ctrl: &C,
    plant: &Params,
    dist: &Disturbance,
    x0: &[f64; 8],
    opts: &Options,
    smp: &Sampling,
    sample: u64,
    obs: &mut O,
) -> Result<Outcome> {
    run_sampled_any(ctrl, plant, dist, x0, opts, smp, sample, obs)
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn run_sampled_impl<
    C: Controller,
    O: SampledObserver<C::State>,
    const LAG: bool,
    const EVERY_POINT: bool,
>(
    ctrl: &C,
    plant: &Params,
    dist: &Disturbance,
    x0: &[f64; 8],
    opts: &Options,
    smp: &Sampling,
    sample: u64,
    obs: &mut O,
) -> Result<Outcome> {
    let h = opts.dt;
    let plant = &Consts::new(plant);
    let n_per = smp.steps_per_period;
    let period = n_per as f64 * h;
    // LAG is `smp.tau > 0`: the plant then receives the lagged input `ua`.
    let inv_tau = 1.0 / smp.tau;
    let noisy = smp.noisy();

    // Plant state [q, qd] and the lagged inputs (zero, and not integrated, without a lag).
    let mut x = *x0;
    let mut ua = [0.0; 3];
    let mut ext = ctrl.initial(x0).ext();
    let first = Command {
        u: [0.0; 3],
        q_meas: [x0[0], x0[1], x0[2], x0[3]],
        qd_meas: [x0[4], x0[5], x0[6], x0[7]],
        ext,
    };
    let mut line = DelayLine::new(smp.delay, first)?;
    let mut in_force = first;
    let mut in_force_finite = true;
    let mut target = [0.0; 3];
    let mut q_prev: Option<[f64; 4]> = None;
    let noise = NoiseAdder::new(smp, sample);
    // The normals of the sampling instants: with one step per period drawn along the stages of
    // the step before (period 0's here), otherwise a block of periods at a time.
    // EVERY_POINT is `n_per == 1`.
    let mut noise_block = NoiseBlock::new(opts.n_steps / n_per);
    let mut w = if noisy && EVERY_POINT {
        noise.normals(0, false)
    } else {
        [0.0; noise::CHANNELS]
    };
    // Grid point k is in period j, at step `phase` of it.
    let (mut j, mut phase) = (0u64, 0u64);
    obs.observe_io(
        &in_force.u,
        &in_force.q_meas,
        &in_force.qd_meas,
        &in_force.ext.into(),
    );

    // Where every grid point is a sampling instant, the law's references a block at a time
    // with `Controller::REF_AHEAD_FOUR`, otherwise each at its grid point.
    let mut grid_refs = GridRefs::new(ctrl, n_per, !C::REF_AHEAD_FOUR);
    for k in 0..=opts.n_steps {
        if opts.cancelled_at(k) {
            return Ok(Outcome::Cancelled { step: k });
        }
        let t = k as f64 * h;
        let q_ref = grid_refs.q_ref(ctrl, k, opts);
        if phase == 0 {
            let r = grid_refs.law_ref(ctrl, k, opts);
            let mut m = x;
            if noisy {
                if !EVERY_POINT {
                    let (seed, sample) = ([noise.seed], [noise.sample]);
                    w = noise_block.at(&seed, &sample, &[true], noise.pairs, j)[0];
                }
                if noise.needs_all(&m) {
                    w = noise.normals(j, true);
                }
                noise.add(&w, &mut m);
            }
            let mut qm = [m[0], m[1], m[2], m[3]];
            let mut qdm = [m[4], m[5], m[6], m[7]];
            for (v, &r) in qm.iter_mut().zip(&smp.resolution_q) {
                if r > 0.0 {
                    *v = r * (*v / r).round_ties_even();
                }
            }
            if smp.difference {
                qdm = match q_prev {
                    None => [0.0; 4],
                    Some(p) => std::array::from_fn(|i| (qm[i] - p[i]) * smp.rate),
                };
            }
            q_prev = Some(qm);
            let mut zz = [0.0; 12];
            zz[..4].copy_from_slice(&qm);
            zz[4..8].copy_from_slice(&qdm);
            zz[8..].copy_from_slice(ext.as_slice());
            let (s, c) = sin_cos(qm[3]);
            let (u, ed) = ctrl.law(&r, &zz, s, c);
            let cmd = Command {
                u,
                q_meas: qm,
                qd_meas: qdm,
                ext,
            };
            // The extension's double integrators advanced exactly over the period, (F1'', F2'')
            // held (zeros without an extension).
            ext = Vector4::new(
                ext[0] + ext[1] * period + 0.5 * ed[1] * period * period,
                ext[1] + ed[1] * period,
                ext[2] + ext[3] * period + 0.5 * ed[3] * period * period,
                ext[3] + ed[3] * period,
            );
            if let Some(c) = line.push(cmd, smp.delay) {
                in_force = c;
                in_force_finite = in_force.u.iter().all(|v| v.is_finite());
                target = clip(&in_force.u, &smp.limit);
                obs.observe_io(
                    &in_force.u,
                    &in_force.q_meas,
                    &in_force.qd_meas,
                    &in_force.ext.into(),
                );
            }
        }
        let applied = if LAG { ua } else { target };
        let ev = ControlEval {
            u: Vector3::from(applied),
            ext_dot: Vector4::zeros(),
            q_ref,
        };
        // The continuous loop's rule for a kept point, plus a finite command in force.
        let q = [x[0], x[1], x[2], x[3]];
        if !(point_ok(&q, &applied, &ev.q_ref.into()) && in_force_finite) {
            return Ok(Outcome::Diverged { step: k, t });
        }
        let zs = C::State::from_parts(
            &Vector4::from(q),
            &Vector4::new(x[4], x[5], x[6], x[7]),
            &in_force.ext,
        );
        obs.observe(k, t, &zs, &ev);
        if k == opts.n_steps {
            break;
        }
        let half = 0.5 * h;
        let (t_mid, t_next) = (t + half, (k + 1) as f64 * h);
        let f = |tt: f64, xx: &[f64; 8], uu: &[f64; 3]| {
            plant_deriv(plant, dist, tt, xx, if LAG { *uu } else { target })
        };
        let g = |uu: &[f64; 3]| lag_deriv(&target, uu, inv_tau);
        // With one step per period the next grid point is a sampling instant: draw its normals
        // along the stages.
        let mut ahead = NoiseAhead::start(&noise, noisy && EVERY_POINT, j + 1, w);
        let (x_next, ua_next) = if LAG {
            let (k1, l1) = (f(t, &x, &ua), g(&ua));
            ahead.pair(&noise, 0);
            let (x2, u2) = (stage(&x, &k1, half), stage(&ua, &l1, half));
            let (k2, l2) = (f(t_mid, &x2, &u2), g(&u2));
            ahead.pair(&noise, 1);
            let (x3, u3) = (stage(&x, &k2, half), stage(&ua, &l2, half));
            let (k3, l3) = (f(t_mid, &x3, &u3), g(&u3));
            ahead.pair(&noise, 2);
            let (x4, u4) = (stage(&x, &k3, h), stage(&ua, &l3, h));
            let (k4, l4) = (f(t_next, &x4, &u4), g(&u4));
            ahead.pair(&noise, 3);
            (
                combine(&x, [&k1, &k2, &k3, &k4], h / 6.0),
                combine(&ua, [&l1, &l2, &l3, &l4], h / 6.0),
            )
        } else {
            let k1 = f(t, &x, &ua);
            ahead.pair(&noise, 0);
            let k2 = f(t_mid, &stage(&x, &k1, half), &ua);
            ahead.pair(&noise, 1);
            let k3 = f(t_mid, &stage(&x, &k2, half), &ua);
            ahead.pair(&noise, 2);
            let k4 = f(t_next, &stage(&x, &k3, h), &ua);
            ahead.pair(&noise, 3);
            (combine(&x, [&k1, &k2, &k3, &k4], h / 6.0), ua)
        };
        w = ahead.z;
        phase += 1;
        if phase == n_per {
            (j, phase) = (j + 1, 0);
        }
        if !(within(&x_next, opts.state_bound) && within(&ua_next, opts.state_bound)) {
            return Ok(Outcome::Diverged {
                step: k + 1,
                t: t_next,
            });
        }
        x = x_next;
        ua = ua_next;
    }
    Ok(Outcome::Completed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{Flatness, Passivity};

    fn plan() -> crate::trajectory::Trajectory {
        let th = std::f64::consts::FRAC_PI_4;
        crate::trajectory::rest_to_rest_tour(&[[0.5, 0.5, th], [0.8, 0.7, 1.0]], &[0.2, 1.5])
            .unwrap()
    }

    struct Rec {
        inner: Recorder,
        u_cmd: Vec<[f64; 3]>,
        pending: [f64; 3],
    }
    impl<S: LoopState> Observer<S> for Rec {
        fn observe(&mut self, k: u64, t: f64, z: &S, ev: &ControlEval) {
            self.inner.observe(k, t, z, ev);
            self.u_cmd.push(self.pending);
        }
    }
    impl<S: LoopState> SampledObserver<S> for Rec {
        fn observe_io(&mut self, u: &[f64; 3], _q: &[f64; 4], _qd: &[f64; 4], _e: &[f64; 4]) {
            self.pending = *u;
        }
    }

    fn hw(limit: f64, tau: f64) -> Vec<f64> {
        let mut v = vec![0.0; HARDWARE_LEN];
        v[13..16].copy_from_slice(&[limit; 3]);
        v[16] = tau;
        v
    }

    #[test]
    fn command_is_held_for_a_period_and_clipped() {
        let p = Params::default();
        let c = Passivity::new(p, plan(), [1.0; 4], [10.0, 10.0, 2.0]).unwrap();
        let opts = Options::new(1e-3, 200, 1e6).unwrap();
        let smp = Sampling::from_slice(10, 100.0, 1, &hw(0.3, 0.0), 0).unwrap();
        let mut obs = Rec {
            inner: Recorder::new(&opts, 1, false).unwrap(),
            u_cmd: Vec::new(),
            pending: [0.0; 3],
        };
        let x0 = [0.45, 0.55, 0.7, 0.75, 0.0, 0.0, 0.0, 0.0];
        let out = run_sampled(&c, &p, &Disturbance::none(), &x0, &opts, &smp, 0, &mut obs);
        assert_eq!(out.unwrap(), Outcome::Completed);
        // One period of delay: zero on [0, 10 ms), then constant on each period.
        assert!(obs.u_cmd[..10].iter().all(|u| *u == [0.0; 3]));
        for k in 10..200 {
            assert_eq!(obs.u_cmd[k], obs.u_cmd[10 * (k / 10)]);
        }
        assert_ne!(obs.u_cmd[10], obs.u_cmd[20]);
        assert!(obs.inner.u.iter().all(|v| v.abs() <= 0.3));
        assert!(obs.u_cmd.iter().any(|u| u.iter().any(|v| v.abs() > 0.3)));
    }

    #[test]
    fn fast_sampling_approaches_the_continuous_loop() {
        let p = Params::default();
        let c = Flatness::new(p, plan(), [[16.0, 32.0, 24.0, 8.0]; 3], [0.0; 4]).unwrap();
        let opts = Options::new(1e-3, 2000, 1e6).unwrap();
        let x0 = [0.45, 0.55, 0.7, 0.75, 0.0, 0.0, 0.0, 0.0];
        let mut cont = MetricsAcc::new(1e-3, opts.settle_band);
        let oc = crate::sim::run(&c, &p, &Disturbance::none(), &x0, &opts, &mut cont);
        let rms = |n_per: u64| {
            let smp =
                Sampling::from_slice(n_per, 1000.0 / n_per as f64, 0, &hw(f64::INFINITY, 0.0), 0)
                    .unwrap();
            let mut acc = MetricsAcc::new(1e-3, opts.settle_band);
            let o = run_sampled(&c, &p, &Disturbance::none(), &x0, &opts, &smp, 0, &mut acc);
            acc.finish(o.unwrap()).rms_error
        };
        let base = cont.finish(oc).rms_error;
        let (d20, d10, d5) = (
            (rms(20) - base).abs(),
            (rms(10) - base).abs(),
            (rms(5) - base).abs(),
        );
        assert!(d5 < d10 && d10 < d20, "{d20} {d10} {d5}");
        // About first order in the period.
        let r = d20 / d10;
        assert!((1.5..3.0).contains(&r), "ratio {r}");
    }

    /// Keeps the command in force at every grid point, as the recorder did before it wrote
    /// them a period at a time.
    struct PerStep {
        io: Io,
        rows: Vec<Io>,
    }
    impl<S: LoopState> Observer<S> for PerStep {
        fn observe(&mut self, _k: u64, _t: f64, _z: &S, _ev: &ControlEval) {
            self.rows.push(self.io);
        }
    }
    impl<S: LoopState> SampledObserver<S> for PerStep {
        fn observe_io(&mut self, u: &[f64; 3], q: &[f64; 4], qd: &[f64; 4], _e: &[f64; 4]) {
            self.io = (*u, *q, *qd);
        }
    }

    #[test]
    fn per_period_recording_is_the_per_step_recording() {
        let p = Params::default();
        let c = Flatness::new(p, plan(), [[16.0, 32.0, 24.0, 8.0]; 3], [0.0; 4]).unwrap();
        let mut v = hw(0.4, 0.02);
        v[..8].copy_from_slice(&[1e-3, 1e-3, 2e-3, 2e-3, 1e-2, 0.0, 2e-2, 0.0]);
        v[8..12].copy_from_slice(&[1e-4; 4]);
        let x0 = [0.45, 0.55, 0.7, 0.75, 0.0, 0.0, 0.0, 0.0];
        for (n_steps, n_per, delay, every) in [(700, 10, 2, 1), (700, 10, 1, 3), (301, 1, 1, 7)] {
            let opts = Options::new(1e-3, n_steps, 1e6).unwrap();
            let smp = Sampling::from_slice(n_per, 1000.0 / n_per as f64, delay, &v, 4).unwrap();
            let mut rec = IoRecorder::new(&opts, every, true).unwrap();
            let none = Disturbance::none();
            let out = run_sampled(&c, &p, &none, &x0, &opts, &smp, 2, &mut rec).unwrap();
            assert_eq!(out, Outcome::Completed);
            let mut all = PerStep {
                io: ([f64::NAN; 3], [f64::NAN; 4], [f64::NAN; 4]),
                rows: Vec::new(),
            };
            run_sampled(&c, &p, &none, &x0, &opts, &smp, 2, &mut all).unwrap();
            let (u, q, qd) = rec.take_io();
            let n = rec.rec.len();
            assert_eq!((u.len(), q.len(), qd.len()), (3 * n, 4 * n, 4 * n));
            for i in 0..n {
                let (wu, wq, wqd) = all.rows[i * every as usize];
                let bits = |a: &[f64]| a.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&u[3 * i..3 * i + 3]), bits(&wu), "row {i}");
                assert_eq!(bits(&q[4 * i..4 * i + 4]), bits(&wq), "row {i}");
                assert_eq!(bits(&qd[4 * i..4 * i + 4]), bits(&wqd), "row {i}");
            }
            // The command changes once per period, after the delay.
            assert_eq!(u[..3], [0.0; 3]);
            assert!(u.chunks(3).any(|r| r != [0.0; 3]));
        }
    }

    #[test]
    fn a_zero_on_a_channel_without_noise_keeps_the_sign_of_the_full_sum() {
        // Noise on the positions only; the rates start at -0, which `-0 + 0 * w` turns into
        // +0 or -0 with the sign of w: the measurement must be that of adding all 8 terms.
        let p = Params::default();
        let c = Passivity::new(p, plan(), [1.0; 4], [10.0, 10.0, 2.0]).unwrap();
        let mut v = hw(f64::INFINITY, 0.0);
        v[..4].copy_from_slice(&[1e-3; 4]);
        let opts = Options::new(1e-3, 20, 1e6).unwrap();
        let smp = Sampling::from_slice(10, 100.0, 0, &v, 9).unwrap();
        let x0 = [0.45, 0.55, 0.7, 0.75, -0.0, -0.0, -0.0, -0.0];
        let mut signs = Vec::new();
        for sample in 0..8 {
            let mut rec = IoRecorder::new(&opts, 1, false).unwrap();
            let none = Disturbance::none();
            run_sampled(&c, &p, &none, &x0, &opts, &smp, sample, &mut rec).unwrap();
            let (_, q, qd) = rec.take_io();
            let w = noise::normals(9, sample, 0);
            for i in 0..4 {
                assert_eq!(q[i].to_bits(), (x0[i] + 1e-3 * w[i]).to_bits());
                let want = -0.0 + 0.0 * w[4 + i];
                assert_eq!(qd[i].to_bits(), want.to_bits(), "sample {sample} rate {i}");
                signs.push(want.is_sign_negative());
            }
        }
        // Both signs occur, so the test tells the full sum from skipping the term.
        assert!(signs.iter().any(|s| *s) && signs.iter().any(|s| !*s));
    }

    #[test]
    fn the_delay_line_releases_each_command_delay_pushes_later() {
        let cmd = |v: f64| Command {
            u: [v; 3],
            q_meas: [v; 4],
            qd_meas: [v; 4],
            ext: Vector4::repeat(v),
        };
        for delay in 0..5 {
            let mut line = DelayLine::new(delay, cmd(-1.0)).unwrap();
            for i in 0..20 {
                let out = line.push(cmd(i as f64), delay).map(|c| c.u[0]);
                let want = (i >= delay).then(|| (i - delay) as f64);
                assert_eq!(out, want, "delay {delay}, push {i}");
            }
        }
    }

    #[test]
    fn bad_hardware_names_the_field() {
        let mut v = hw(1.0, 0.0);
        v[0] = -1.0;
        let e = Sampling::from_slice(1, 1000.0, 0, &v, 0).unwrap_err();
        assert_eq!(e.field(), "noise_q");
        let mut v = hw(1.0, 0.0);
        v[12] = 0.5;
        assert_eq!(
            Sampling::from_slice(1, 1000.0, 0, &v, 0)
                .unwrap_err()
                .field(),
            "velocity"
        );
        assert_eq!(
            Sampling::from_slice(1, 1000.0, 0, &hw(0.0, 0.0), 0)
                .unwrap_err()
                .field(),
            "limit"
        );
        assert_eq!(
            Sampling::from_slice(1, 1000.0, 0, &hw(1.0, -1.0), 0)
                .unwrap_err()
                .field(),
            "time_constant"
        );
        assert_eq!(
            Sampling::from_slice(0, 1000.0, 0, &hw(1.0, 0.0), 0)
                .unwrap_err()
                .field(),
            "control_rate"
        );
    }
}
