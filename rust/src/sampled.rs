//! Sampled-data closed loop: the law once per control period on the measured state, its
//! command held (zero-order hold), delayed by whole periods, clipped and lagged by the actuator;
//! the plant integrated by RK4 at `dt` between switches (which fall on the grid, so the hold is
//! integrated exactly). Semantics: `docs/sampled_data.md`.

use nalgebra::{SVector, Vector3, Vector4};

use crate::control::{ControlEval, Controller, LoopState};
use crate::disturbance::Disturbance;
use crate::error::{Error, Result};
use crate::model::Consts;
use crate::noise;
use crate::params::Params;
use crate::real::sin_cos;
use crate::sim::{point_ok, MetricsAcc, Observer, Options, Outcome, Recorder};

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
}

/// Plant state of the sampled loop: `[q, qd, u_a]` (u_a: the lagged inputs, zero without lag).
type PlantState = SVector<f64, 11>;

/// What one sampling instant produced: the command and what it was computed from.
#[derive(Clone, Copy, Debug)]
struct Command {
    u: [f64; 3],
    q_meas: [f64; 4],
    qd_meas: [f64; 4],
    ext: Vector4<f64>,
}

/// A fixed-size ring of commands in flight (the delay line).
struct DelayLine {
    buf: Vec<Command>,
    head: usize,
    len: usize,
}

impl DelayLine {
    fn new(delay: usize, fill: Command) -> Result<Self> {
        let mut buf = Vec::new();
        buf.try_reserve_exact(delay + 1)
            .map_err(|_| Error::invalid("control_delay", "cannot allocate the delay line"))?;
        buf.resize(delay + 1, fill);
        Ok(DelayLine {
            buf,
            head: 0,
            len: 0,
        })
    }

    /// Push the newest command; returns the one that now comes into force, if any.
    fn push(&mut self, c: Command, delay: usize) -> Option<Command> {
        let cap = self.buf.len();
        self.buf[(self.head + self.len) % cap] = c;
        self.len += 1;
        if self.len > delay {
            let out = self.buf[self.head];
            self.head = (self.head + 1) % cap;
            self.len -= 1;
            Some(out)
        } else {
            None
        }
    }
}

/// Receives, besides the grid points, the command in force and its measurement there.
pub trait SampledObserver<S: LoopState>: Observer<S> {
    /// Called before [`Observer::observe`] at every grid point.
    fn observe_io(&mut self, u_cmd: &[f64; 3], q_meas: &[f64; 4], qd_meas: &[f64; 4]);
}

/// Records every `every`-th grid point like [`Recorder`], plus the command in force and its
/// measurement there.
#[derive(Debug)]
pub struct IoRecorder {
    /// The state, input and reference records.
    pub rec: Recorder,
    /// Command in force, row-major (n, 3).
    pub u_cmd: Vec<f64>,
    /// Measured q the command was computed from, row-major (n, 4).
    pub q_meas: Vec<f64>,
    /// Measured rates the command was computed from, row-major (n, 4).
    pub qd_meas: Vec<f64>,
    pending: ([f64; 3], [f64; 4], [f64; 4]),
}

impl IoRecorder {
    /// A recorder for `opts.n_steps` steps keeping every `every`-th point (allocated up front
    /// and fallibly).
    pub fn new(opts: &Options, every: u64, has_ext: bool) -> Result<Self> {
        let rec = Recorder::new(opts, every, has_ext)?;
        // Recorder::new has checked `every` and the record count against the caps.
        let n = (opts.n_steps / every + 1) as usize;
        Ok(IoRecorder {
            rec,
            u_cmd: try_vec("u_cmd", 3 * n)?,
            q_meas: try_vec("q_meas", 4 * n)?,
            qd_meas: try_vec("qdot_meas", 4 * n)?,
            pending: ([0.0; 3], [0.0; 4], [0.0; 4]),
        })
    }
}

fn try_vec(field: &'static str, n: usize) -> Result<Vec<f64>> {
    let mut v = Vec::new();
    v.try_reserve_exact(n)
        .map_err(|_| Error::invalid(field, format!("cannot allocate {n} values")))?;
    Ok(v)
}

impl<S: LoopState> Observer<S> for IoRecorder {
    #[inline]
    fn observe(&mut self, k: u64, t: f64, z: &S, ev: &ControlEval) {
        let before = self.rec.len();
        self.rec.observe(k, t, z, ev);
        if self.rec.len() > before {
            let (u, q, qd) = &self.pending;
            self.u_cmd.extend_from_slice(u);
            self.q_meas.extend_from_slice(q);
            self.qd_meas.extend_from_slice(qd);
        }
    }
}

impl<S: LoopState> SampledObserver<S> for IoRecorder {
    #[inline]
    fn observe_io(&mut self, u_cmd: &[f64; 3], q_meas: &[f64; 4], qd_meas: &[f64; 4]) {
        self.pending = (*u_cmd, *q_meas, *qd_meas);
    }
}

impl<S: LoopState> SampledObserver<S> for MetricsAcc {
    #[inline]
    fn observe_io(&mut self, _u_cmd: &[f64; 3], _q_meas: &[f64; 4], _qd_meas: &[f64; 4]) {}
}

#[inline(always)]
fn clip(u: &[f64; 3], limit: &[f64; 3]) -> [f64; 3] {
    std::array::from_fn(|i| u[i].clamp(-limit[i], limit[i]))
}

/// Plant derivative with the held (clipped) command `target`.
#[inline(always)]
fn plant_deriv(
    plant: &Consts<f64>,
    dist: &Disturbance,
    t: f64,
    z: &PlantState,
    target: &[f64; 3],
    inv_tau: Option<f64>,
) -> PlantState {
    let q = [z[0], z[1], z[2], z[3]];
    let qd = [z[4], z[5], z[6], z[7]];
    let mut u = match inv_tau {
        Some(_) => [z[8], z[9], z[10]],
        None => *target,
    };
    if dist.is_active() {
        let d = dist.eval(t);
        for i in 0..3 {
            u[i] += d[i];
        }
    }
    let (s, c) = sin_cos(q[3]);
    let qdd = plant.accel(&q, &qd, &u, s, c);
    let mut out = PlantState::zeros();
    for i in 0..4 {
        out[i] = qd[i];
        out[4 + i] = qdd[i];
    }
    if let Some(k) = inv_tau {
        for i in 0..3 {
            out[8 + i] = (target[i] - z[8 + i]) * k;
        }
    }
    out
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
        if crate::real::has_avx2_fma() {
            // SAFETY: both features were just detected on this CPU.
            return unsafe { run_sampled_avx2(ctrl, plant, dist, x0, opts, smp, sample, obs) };
        }
    }
    run_sampled_impl(ctrl, plant, dist, x0, opts, smp, sample, obs)
}

/// [`run_sampled_impl`] compiled for AVX2.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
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
    run_sampled_impl(ctrl, plant, dist, x0, opts, smp, sample, obs)
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn run_sampled_impl<C: Controller, O: SampledObserver<C::State>>(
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
    let lag = smp.tau > 0.0;
    let inv_tau = if lag { Some(1.0 / smp.tau) } else { None };
    let noisy = smp.noisy();

    let mut z = PlantState::zeros();
    z.fixed_rows_mut::<8>(0).copy_from_slice(x0);
    let z_ctrl0 = ctrl.initial(x0);
    let mut ext = z_ctrl0.ext();
    let first = Command {
        u: [0.0; 3],
        q_meas: [x0[0], x0[1], x0[2], x0[3]],
        qd_meas: [x0[4], x0[5], x0[6], x0[7]],
        ext,
    };
    let mut line = DelayLine::new(smp.delay, first)?;
    let mut in_force = first;
    let mut target = [0.0; 3];
    let mut q_prev: Option<[f64; 4]> = None;

    for k in 0..=opts.n_steps {
        if opts.cancelled_at(k) {
            return Ok(Outcome::Cancelled { step: k });
        }
        let t = k as f64 * h;
        if k % n_per == 0 {
            let j = k / n_per;
            let mut qm = [z[0], z[1], z[2], z[3]];
            let mut qdm = [z[4], z[5], z[6], z[7]];
            if noisy {
                let w = noise::normals(smp.seed, sample, j);
                for i in 0..4 {
                    qm[i] += smp.noise_q[i] * w[i];
                    qdm[i] += smp.noise_qd[i] * w[4 + i];
                }
            }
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
            let (u, ed) = ctrl.law(&ctrl.reference(t), &zz, s, c);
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
                target = clip(&in_force.u, &smp.limit);
            }
        }
        let applied = if lag { [z[8], z[9], z[10]] } else { target };
        let ev = ControlEval {
            u: Vector3::from(applied),
            ext_dot: Vector4::zeros(),
            q_ref: C::q_ref(&ctrl.reference(t)),
        };
        // The continuous loop's rule for a kept point, plus a finite command in force.
        let q = [z[0], z[1], z[2], z[3]];
        let finite =
            point_ok(&q, &applied, &ev.q_ref.into()) && in_force.u.iter().all(|v| v.is_finite());
        if !finite {
            return Ok(Outcome::Diverged { step: k, t });
        }
        let zs = C::State::from_parts(
            &z.fixed_rows::<4>(0).into_owned(),
            &z.fixed_rows::<4>(4).into_owned(),
            &in_force.ext,
        );
        obs.observe_io(&in_force.u, &in_force.q_meas, &in_force.qd_meas);
        obs.observe(k, t, &zs, &ev);
        if k == opts.n_steps {
            break;
        }
        let half = 0.5 * h;
        let f = |tt: f64, zz: &PlantState| plant_deriv(plant, dist, tt, zz, &target, inv_tau);
        let k1 = f(t, &z);
        let k2 = f(t + half, &(z + k1 * half));
        let k3 = f(t + half, &(z + k2 * half));
        let k4 = f((k + 1) as f64 * h, &(z + k3 * h));
        let next = z + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0);
        if !next
            .iter()
            .all(|v| v.is_finite() && v.abs() <= opts.state_bound)
        {
            return Ok(Outcome::Diverged {
                step: k + 1,
                t: (k + 1) as f64 * h,
            });
        }
        z = next;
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
        fn observe_io(&mut self, u: &[f64; 3], _q: &[f64; 4], _qd: &[f64; 4]) {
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
