//! The one-trajectory loop's critical path: the longest chain of dependent floating-point
//! operations through its RK4 steps, at this CPU's latency per operation, measured here
//! (`critical_path [reps] [steps]`).
//!
//! Every step needs the state of the step before, so no schedule of the loop's operations, on
//! any number of execution units, runs a step in less than the longest dependency path through
//! it. The law and the plant are written once over [`Real`]; here they run over [`Lat`], a
//! number that carries, besides its value, the time at which it can be ready at the earliest: an
//! operation's result is ready one latency after the later of its operands. The loop's
//! operations are the same (the values are compared bitwise with the loop's own run), the
//! references evaluated ahead are inputs ready at time zero (off the chain, as in the loop),
//! and a lower bound is kept: loads, stores, bitwise operations (a negation, an absolute value,
//! sin/cos's choice of quadrant) and branches cost nothing, and every latency is the fastest
//! of `reps` measurements of a chain of that operation.
//!
//! Prints, for both laws on the paper scenario (40,000 steps of 1 ms, or the first `steps`),
//! the critical path per step over the run at rest (the first 10,000 steps) and over the whole
//! run, how many operations of each kind it holds, and the loop's own time per step (metrics
//! only, medians and minima of `reps` runs) beside it.

use std::f64::consts::FRAC_PI_4;
use std::hint::black_box;
use std::ops::{Add, Div, Mul, Neg, Sub};
use std::time::Instant;

use _core::control::{Controller, Flatness, LoopState, Passivity};
use _core::disturbance::Disturbance;
use _core::integrate::{lanes_axpy, lanes_rk4_update};
use _core::metrics::Outcome;
use _core::model::Consts;
use _core::real::{sin_cos, Real, COS_C, PIO2_1, PIO2_2, PIO2_3, ROUNDER, SIN_C, TWO_OVER_PI};
use _core::sim::{run, MetricsAcc, Options, Recorder};
use _core::trajectory::rest_to_rest_tour;
use _core::Params;

/// The latencies [ns] the critical path is counted with.
#[derive(Clone, Copy, Debug)]
struct Latency {
    add: f64,
    mul: f64,
    div: f64,
}

/// How many operations of each kind a path holds (additions and subtractions together).
#[derive(Clone, Copy, Debug, Default)]
struct Count {
    add: u32,
    mul: u32,
    div: u32,
}

/// A value and the earliest time [ns] it can be ready, with the operations on the path that
/// makes it so. Constants are ready at time zero (`Default`: zero, ready at time zero).
#[derive(Clone, Copy, Debug, Default)]
struct Lat {
    v: f64,
    ready: f64,
    path: Count,
}

thread_local! {
    static LATENCY: std::cell::Cell<Latency> =
        const { std::cell::Cell::new(Latency { add: 0.0, mul: 0.0, div: 0.0 }) };
}

/// The kinds of operation a path is counted in.
#[derive(Clone, Copy)]
enum Op {
    Add,
    Mul,
    Div,
}

impl Lat {
    fn input(v: f64) -> Lat {
        Lat {
            v,
            ready: 0.0,
            path: Count::default(),
        }
    }

    /// The result `v` of the operation `op` on `a` and `b`: ready one latency after the later.
    fn op(v: f64, a: Lat, b: Lat, op: Op) -> Lat {
        let first = if a.ready >= b.ready { a } else { b };
        let (lat, mut path) = (LATENCY.get(), first.path);
        let latency = match op {
            Op::Add => {
                path.add += 1;
                lat.add
            }
            Op::Mul => {
                path.mul += 1;
                lat.mul
            }
            Op::Div => {
                path.div += 1;
                lat.div
            }
        };
        Lat {
            v,
            ready: first.ready + latency,
            path,
        }
    }
}

impl Add for Lat {
    type Output = Lat;
    fn add(self, b: Lat) -> Lat {
        Lat::op(self.v + b.v, self, b, Op::Add)
    }
}

impl Sub for Lat {
    type Output = Lat;
    fn sub(self, b: Lat) -> Lat {
        Lat::op(self.v - b.v, self, b, Op::Add)
    }
}

impl Mul for Lat {
    type Output = Lat;
    fn mul(self, b: Lat) -> Lat {
        Lat::op(self.v * b.v, self, b, Op::Mul)
    }
}

impl Div for Lat {
    type Output = Lat;
    fn div(self, b: Lat) -> Lat {
        Lat::op(self.v / b.v, self, b, Op::Div)
    }
}

impl Neg for Lat {
    type Output = Lat;
    fn neg(self) -> Lat {
        Lat { v: -self.v, ..self }
    }
}

impl Real for Lat {
    fn splat(v: f64) -> Lat {
        Lat::input(v)
    }

    /// The arithmetic of `real::sin_cos` in its order (Cody-Waite reduction, then the two
    /// polynomials); the quadrant's choice and signs are free. The result's values are
    /// checked bitwise against `real::sin_cos`, which proves the operations the same.
    fn sin_cos(self) -> (Lat, Lat) {
        let sp = Lat::splat;
        let ax = Lat {
            v: self.v.abs(),
            ..self
        };
        let t = ax * sp(TWO_OVER_PI) + sp(ROUNDER);
        let j = t - sp(ROUNDER);
        let z = ((ax - j * sp(PIO2_1)) - j * sp(PIO2_2)) - j * sp(PIO2_3);
        let zz = z * z;
        let horner = |c: &[f64; 6]| {
            let mut acc = sp(c[0]);
            for &ci in &c[1..] {
                acc = acc * zz + sp(ci);
            }
            acc
        };
        let ps = z + z * zz * horner(&SIN_C);
        let pc = sp(1.0) - sp(0.5) * zz + zz * zz * horner(&COS_C);
        let (s, c) = sin_cos(self.v);
        let quad = t.v.to_bits() & 3;
        let (ms, mc) = if quad & 1 == 1 { (pc, ps) } else { (ps, pc) };
        assert!(
            s.abs().to_bits() == ms.v.abs().to_bits() && c.abs().to_bits() == mc.v.abs().to_bits(),
            "sin_cos({}) is not these operations",
            self.v
        );
        (Lat { v: s, ..ms }, Lat { v: c, ..mc })
    }

    const WIDTH: usize = 1;

    fn lane(&self, _i: usize) -> f64 {
        self.v
    }

    fn set_lane(&mut self, _i: usize, v: f64) {
        self.v = v;
    }
}

/// The fastest of `reps` chains of 100,000 dependent operations `f`, in ns per operation.
fn chain_latency(reps: usize, f: impl Fn(f64) -> f64) -> f64 {
    const N: usize = 100_000;
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let mut x = black_box(1.0_f64);
        let t0 = Instant::now();
        for _ in 0..N {
            x = f(x);
        }
        black_box(x);
        best = best.min(t0.elapsed().as_secs_f64() * 1e9 / N as f64);
    }
    best
}

fn measure_latency(reps: usize) -> Latency {
    let (y, m) = (black_box(1e-300_f64), black_box(1.000_000_000_1_f64));
    let d = black_box(1.000_000_000_1_f64);
    Latency {
        add: chain_latency(reps, |x| x + y),
        mul: chain_latency(reps, |x| x * m),
        div: chain_latency(reps, |x| x / d),
    }
}

/// The loop's steps over `Lat`, as `sim::run_impl` computes them on the nominal plant without
/// a disturbance (`closed_loop_ref`, RK4 in `rk4_step_with_k1`'s order, through the lanes
/// kernels' stage helpers), from `x0` for `steps` steps: the entry of the state ready last at
/// each step boundary in `marks` and at the end, then the final state.
fn lat_run<C: Controller>(c: &C, x0: &[f64; 8], h: f64, steps: u64, marks: &[u64]) -> Vec<Lat> {
    let model = match c.model_consts() {
        Some(m) => *m,
        None => Consts::new(c.params()),
    };
    let k = Consts::<Lat>::splat(&model);
    let dim = C::State::DIM;
    let f = |t: f64, z: &[Lat; 12]| -> [Lat; 12] {
        let r = c.reference(t);
        let (s, cc) = z[3].sin_cos();
        let (u, ext_dot) = c.law(&r, z, s, cc);
        let q = [z[0], z[1], z[2], z[3]];
        let qd = [z[4], z[5], z[6], z[7]];
        let qdd = k.accel(&q, &qd, &u, s, cc);
        let mut d = [Lat::input(0.0); 12];
        d[..4].copy_from_slice(&qd);
        d[4..8].copy_from_slice(&qdd);
        d[8..].copy_from_slice(&ext_dot);
        d
    };
    let z0 = c.initial(x0);
    let mut z = [Lat::input(0.0); 12];
    for (zi, &v) in z.iter_mut().zip(z0.as_slice()) {
        *zi = Lat::input(v);
    }
    let half = 0.5 * h;
    let mut at_marks = Vec::new();
    for step in 0..steps {
        if marks.contains(&step) {
            at_marks.push(latest(&z[..dim]));
        }
        let t = step as f64 * h;
        let (t_mid, t_next) = (t + half, (step + 1) as f64 * h);
        let k1 = f(t, &z);
        let k2 = f(t_mid, &lanes_axpy(&z, &k1, half));
        let k3 = f(t_mid, &lanes_axpy(&z, &k2, half));
        let k4 = f(t_next, &lanes_axpy(&z, &k3, h));
        lanes_rk4_update(&mut z, [&k1, &k2, &k3, &k4], h);
    }
    at_marks.push(latest(&z[..dim]));
    at_marks.extend(z[..dim].iter().copied());
    at_marks
}

/// The entry of `z` ready last.
fn latest(z: &[Lat]) -> Lat {
    *z.iter()
        .max_by(|a, b| a.ready.total_cmp(&b.ready))
        .expect("a state")
}

/// Wall ns per step of the loop itself (metrics only): median and minimum of `reps` runs.
fn loop_ns<C: Controller>(c: &C, x0: &[f64; 8], opts: &Options, reps: usize) -> (f64, f64) {
    let mut v = Vec::new();
    for _ in 0..reps {
        let mut acc = MetricsAcc::new(opts.dt, opts.settle_band);
        let t0 = Instant::now();
        let out = run(c, c.params(), &Disturbance::none(), x0, opts, &mut acc);
        v.push(t0.elapsed().as_secs_f64() * 1e9 / opts.n_steps as f64);
        assert!(matches!(out, Outcome::Completed), "{out:?}");
        black_box(acc.finish(out));
    }
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[0])
}

fn report<C: Controller>(name: &str, c: &C, reps: usize, steps: u64) {
    let x0 = [0.4, 0.4, 0.6, 0.6, 0.0, 0.0, 0.0, 0.0];
    let h = 1e-3;
    let rest = 10_000.min(steps);
    let marks = [rest];
    let lat = lat_run(c, &x0, h, steps, &marks);
    // The values are the loop's own, bit for bit.
    let opts = Options::new(h, steps, 1e6).expect("valid options");
    let mut rec = Recorder::new(&opts, steps, C::State::DIM == 12).expect("recorder");
    let out = run(c, c.params(), &Disturbance::none(), &x0, &opts, &mut rec);
    assert!(matches!(out, Outcome::Completed), "{out:?}");
    let z_loop = rec.q[4..8]
        .iter()
        .chain(&rec.qd[4..8])
        .chain(rec.ext.get(4..8).unwrap_or(&[]));
    for (a, b) in lat[2..].iter().zip(z_loop) {
        assert_eq!(
            a.v.to_bits(),
            b.to_bits(),
            "{name}: not the loop's operations"
        );
    }
    let (at_rest, whole) = (lat[0], lat[1]);
    let per = |l: &Lat, n: u64| {
        let p = l.path;
        format!(
            "{:.1} ns ({:.1} additions, {:.1} multiplications, {:.2} divisions)",
            l.ready / n as f64,
            p.add as f64 / n as f64,
            p.mul as f64 / n as f64,
            p.div as f64 / n as f64
        )
    };
    let (rest_med, rest_min) = loop_ns(c, &x0, &Options::new(h, rest, 1e6).unwrap(), reps);
    let (all_med, all_min) = loop_ns(c, &x0, &opts, reps);
    println!(
        "{name}: critical path per step at rest (steps 0..{rest}) {}; the loop {rest_med:.1} \
         (min {rest_min:.1}) ns per step",
        per(&at_rest, rest)
    );
    println!(
        "{name}: critical path per step over {steps} steps {}; the loop {all_med:.1} \
         (min {all_min:.1}) ns per step",
        per(&whole, steps)
    );
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let reps: usize = args
        .get(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(11)
        .max(1);
    let steps: u64 = args
        .get(2)
        .and_then(|s| s.parse().ok())
        .unwrap_or(40_000)
        .max(1);
    let lat = measure_latency(reps);
    LATENCY.set(lat);
    println!(
        "latency (fastest of {reps} chains of 100,000): addition {:.3} ns, multiplication {:.3}, \
         division {:.3}",
        lat.add, lat.mul, lat.div
    );
    let (a, b) = ([0.5, 0.5, FRAC_PI_4], [1.5, 1.5, FRAC_PI_4]);
    let traj = rest_to_rest_tour(&[a, b], &[10.0, 30.0]).expect("valid plan");
    let p = Params::default();
    let pbc = Passivity::new(p, traj.clone(), [1.0; 4], [10.0, 10.0, 2.0]).expect("gains");
    report("pbc", &pbc, reps, steps);
    let fl = Flatness::new(p, traj, [[16.0, 32.0, 24.0, 8.0]; 3], [0.0; 4]).expect("gains");
    report("flatness", &fl, reps, steps);
}
