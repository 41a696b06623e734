//! What the sensor noise costs the sampled-data loop, against the platform's floor for it,
//! alternated in one process so that a noisy machine treats them alike (`noise_floor
//! <pbc|flatness> [reps] [rate]`).
//!
//! The paper scenario (40 s of 1 ms steps), the suite's full hardware model (noise on all
//! eight channels, quantisation, a one-period delay, limits and a 20 ms lag) at `rate` Hz
//! (default 100), every step recorded (with `METRICS=1` in the environment, metrics only).
//! Each round runs, in turn: the continuous loop; the sampled loop; the sampled loop without
//! the noise (its quantisation kept); the run's normals alone, drawn as the loop draws them
//! (`noise::normals_sorted_into`, 64 periods at a time, in the loop's AVX2 build when the CPU
//! has it); and their floor: only the `ln`, `sqrt`, `sin` and `cos` of the platform on the
//! same uniforms (prepared before the timing, each block of periods in exact ascending order
//! of angle, `noise::normal_pair`), whose bits the results keep; and the generator's words
//! alone (two Philox blocks per period, scalar). A recorded run's buffers go back to `pool`
//! after it, as the extension's arrays give theirs back when Python frees them. Prints the
//! median and the minimum of each per RK4 step over `reps` rounds (default 21), and the two
//! margins: what the sampled loop without the noise saves against the continuous loop, and
//! what the floor costs.
//!
//! `noise_floor order [reps]`: what the order of the angles does to those calls alone (see
//! `order`).

use std::f64::consts::FRAC_PI_4;
use std::hint::black_box;
use std::time::Instant;

use _core::control::{Controller, Flatness, LoopState, Passivity};
use _core::disturbance::Disturbance;
use _core::metrics::Outcome;
use _core::noise;
use _core::pool;
use _core::sampled::{run_sampled, IoRecorder, Sampling, HARDWARE_LEN};
use _core::sim::{run, MetricsAcc, Options, Recorder};
use _core::trajectory::rest_to_rest_tour;
use _core::Params;

const X0: [f64; 8] = [0.4, 0.4, 0.6, 0.6, 0.0, 0.0, 0.0, 0.0];
const SEED: u64 = 3;
const SAMPLE: u64 = 0;
const BLOCK: usize = noise::MAX_STREAMS;

/// The suite's full hardware model (`benches/suite_modes.py`'s `hardware`), with or without
/// the sensor's noise.
fn hardware(noisy: bool) -> [f64; HARDWARE_LEN] {
    let n = if noisy { 1.0 } else { 0.0 };
    [
        1e-3 * n,
        1e-3 * n,
        2e-3 * n,
        2e-3 * n,
        1e-2 * n,
        1e-2 * n,
        2e-2 * n,
        2e-2 * n,
        1e-4,
        1e-4,
        1e-3,
        1e-3,
        0.0,
        5.0,
        5.0,
        2.0,
        0.02,
    ]
}

/// Wall seconds of one run, and a value of its results (so that it cannot be elided).
fn timed<C: Controller>(c: &C, opts: &Options, smp: Option<&Sampling>) -> (f64, f64) {
    let p = *c.params();
    let none = Disturbance::none();
    let metrics = std::env::var_os("METRICS").is_some();
    let t0 = Instant::now();
    let (out, v) = match (smp, metrics) {
        (None, false) => {
            let mut rec = Recorder::new(opts, 1, C::State::DIM == 12).unwrap();
            let out = run(c, &p, &none, &X0, opts, &mut rec);
            let v = rec.q[rec.q.len() - 1];
            give_back(rec, [Vec::new(), Vec::new(), Vec::new()]);
            (out, v)
        }
        (Some(s), false) => {
            let mut rec = IoRecorder::new(opts, 1, C::State::DIM == 12).unwrap();
            let out = run_sampled(c, &p, &none, &X0, opts, s, SAMPLE, &mut rec).unwrap();
            let (u_cmd, q_meas, qd_meas) = rec.take_io();
            let v = rec.rec.q[rec.rec.q.len() - 1] + u_cmd[u_cmd.len() - 1];
            give_back(rec.rec, [u_cmd, q_meas, qd_meas]);
            (out, v)
        }
        (None, true) => {
            let mut acc = MetricsAcc::new(opts.dt, opts.settle_band);
            let out = run(c, &p, &none, &X0, opts, &mut acc);
            (out, acc.finish(out).to_array()[0])
        }
        (Some(s), true) => {
            let mut acc = MetricsAcc::new(opts.dt, opts.settle_band);
            let out = run_sampled(c, &p, &none, &X0, opts, s, SAMPLE, &mut acc).unwrap();
            (out, acc.finish(out).to_array()[0])
        }
    };
    let dt = t0.elapsed().as_secs_f64();
    assert!(matches!(out, Outcome::Completed), "{out:?}");
    (dt, v)
}

/// The buffers of a recorded run back to `pool`, as the extension's arrays give theirs when
/// Python frees them: the next run writes to memory already mapped, as it does from Python.
fn give_back(rec: Recorder, io: [Vec<f64>; 3]) {
    for v in [rec.t, rec.q, rec.qd, rec.u, rec.q_ref, rec.ext]
        .into_iter()
        .chain(io)
    {
        pool::give(v);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi2")]
unsafe fn sorted_avx2(
    periods: &[u64; BLOCK],
    draw: &[bool; BLOCK],
    out: &mut [[f64; 8]; BLOCK],
    scratch: &mut noise::SortScratch,
) {
    sorted_any(periods, draw, out, scratch)
}

#[inline(always)]
fn sorted_any(
    periods: &[u64; BLOCK],
    draw: &[bool; BLOCK],
    out: &mut [[f64; 8]; BLOCK],
    scratch: &mut noise::SortScratch,
) {
    let pairs = noise::ALL_PAIRS;
    let (seeds, samples) = ([SEED; BLOCK], [SAMPLE; BLOCK]);
    noise::normals_sorted_into(&seeds, &samples, periods, draw, pairs, out, scratch)
}

/// The normals of a block of periods as the loop draws them (in its AVX2 build when the CPU
/// has it).
fn sorted(
    periods: &[u64; BLOCK],
    draw: &[bool; BLOCK],
    out: &mut [[f64; 8]; BLOCK],
    scratch: &mut noise::SortScratch,
) {
    #[cfg(target_arch = "x86_64")]
    if _core::real::has_avx2_fma() && std::is_x86_feature_detected!("bmi2") {
        // SAFETY: the three features were just detected on this CPU.
        return unsafe { sorted_avx2(periods, draw, out, scratch) };
    }
    sorted_any(periods, draw, out, scratch)
}

/// The normals of periods `0..=last`, a block at a time as the loop draws them: wall seconds
/// and their sum.
fn draw_alone(last: u64) -> (f64, f64) {
    let mut out = [[0.0; 8]; BLOCK];
    let mut scratch = noise::SortScratch::default();
    let t0 = Instant::now();
    let mut sum = 0.0;
    let mut j = 0;
    while j <= last {
        let periods: [u64; BLOCK] = std::array::from_fn(|k| j + k as u64);
        let draw = periods.map(|p| p <= last);
        sorted(black_box(&periods), &draw, &mut out, &mut scratch);
        sum += out.iter().flatten().sum::<f64>();
        j += BLOCK as u64;
    }
    (t0.elapsed().as_secs_f64(), sum)
}

/// The raw words of periods `0..=last` alone (two Philox blocks each, [`noise::raw_words`],
/// scalar): wall seconds and a value of them.
fn words_alone(last: u64) -> (f64, f64) {
    let t0 = Instant::now();
    let mut x = 0u64;
    for period in 0..=last {
        let w = noise::raw_words(SEED, black_box(SAMPLE), period);
        x ^= w.iter().fold(0, |a, b| a ^ b);
    }
    (t0.elapsed().as_secs_f64(), (x >> 11) as f64)
}

/// The platform's calls alone on the prepared uniforms: wall seconds and the normals' sum.
fn floor(u: &[(f64, f64)]) -> (f64, f64) {
    let t0 = Instant::now();
    let mut sum = 0.0;
    for &(u1, u2) in u {
        let (c, s) = noise::normal_pair(u1, u2);
        sum += c + s;
    }
    (t0.elapsed().as_secs_f64(), sum)
}

fn report<C: Controller>(name: &str, c: &C, reps: usize, rate: f64) {
    let opts = Options::new(1e-3, 40_000, 1e6).expect("valid options");
    let n_per = (1.0 / (rate * opts.dt)).round() as u64;
    let smp = |noisy: bool| {
        Sampling::from_slice(n_per, rate, 1, &hardware(noisy), SEED).expect("valid sampling")
    };
    let (noisy, quiet) = (smp(true), smp(false));
    let last = opts.n_steps / n_per;
    // The run's uniforms, each block of periods in exact ascending order of angle.
    let u = ordered(last + 1, 4 * BLOCK, usize::MAX);
    let mut t: [Vec<f64>; 6] = Default::default();
    let mut check = 0.0;
    for _ in 0..reps {
        let runs = [
            timed(c, &opts, None),
            timed(c, &opts, Some(&noisy)),
            timed(c, &opts, Some(&quiet)),
            draw_alone(last),
            floor(&u),
            words_alone(last),
        ];
        for (v, (dt, x)) in t.iter_mut().zip(runs) {
            v.push(dt);
            check += x;
        }
    }
    let per = 1e9 / opts.n_steps as f64;
    let [cont, samp, quiet, draw, flo, words] = t.map(|mut v| {
        v.sort_by(f64::total_cmp);
        (v[v.len() / 2] * per, v[0] * per)
    });
    let what = if std::env::var_os("METRICS").is_some() {
        "metrics only"
    } else {
        "every step recorded"
    };
    println!(
        "{name}, {rate} Hz ({n_per} steps per period), {what}, ns per RK4 step, median (min) \
         of {reps}:\n  continuous {:.1} ({:.1})\n  sampled {:.1} ({:.1})\n  sampled without \
         noise {:.1} ({:.1})\n  the run's normals alone {:.1} ({:.1})\n  their floor (ln, sqrt, \
         sin, cos alone) {:.1} ({:.1})\n  the words alone (two Philox blocks per period, \
         scalar) {:.1} ({:.1})\n  continuous - sampled without noise = {:.1}; floor = \
         {:.1}; continuous / sampled = {:.3} [{check:.3}]",
        cont.0,
        cont.1,
        samp.0,
        samp.1,
        quiet.0,
        quiet.1,
        draw.0,
        draw.1,
        flo.0,
        flo.1,
        words.0,
        words.1,
        cont.0 - quiet.0,
        flo.0,
        cont.0 / samp.0,
    );
}

/// The Box–Muller uniforms of `n` periods in blocks of `block` pairs, each block in ascending
/// order of its angles' bucket out of `buckets` (in stream order within a bucket, as
/// `noise::normals_sorted_into` takes them); `buckets` 0: in stream order, `usize::MAX`: in
/// exact ascending order of angle.
fn ordered(n: u64, block: usize, buckets: usize) -> Vec<(f64, f64)> {
    let u: Vec<(f64, f64)> = (0..n)
        .flat_map(|period| {
            let w = noise::raw_words(SEED, SAMPLE, period);
            (0..4).map(move |p| noise::uniforms(w[2 * p], w[2 * p + 1]))
        })
        .collect();
    let mut out = Vec::with_capacity(u.len());
    for c in u.chunks(block) {
        let mut v = c.to_vec();
        match buckets {
            0 => {}
            usize::MAX => v.sort_by(|a, b| a.1.total_cmp(&b.1)),
            // Stable: a bucket's pairs keep their order.
            _ => v.sort_by_key(|x| (x.1 * buckets as f64) as usize),
        }
        out.extend(v);
    }
    out
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi2")]
unsafe fn floor_avx2(u: &[(f64, f64)]) -> (f64, f64) {
    floor(u)
}

/// What the order of the angles does to the platform's calls (`noise_floor order [reps]`):
/// Box–Muller's calls alone on the uniforms of 100 000 periods (four pairs each) in stream
/// order, sorted into eight buckets by blocks of 32 pairs (eight periods, or eight samples at
/// one period), in exact order by blocks of 32, and sorted into 64 buckets by blocks of 256
/// (64 periods, or eight samples at eight periods: `noise::normals_sorted_into`'s blocks), ns
/// per period (four pairs), median (min) of `reps` rounds alternated.
fn order(reps: usize) {
    let n = 100_000;
    let orders = [
        ("stream order", ordered(n, 32, 0)),
        ("8 buckets by 32 pairs", ordered(n, 32, 8)),
        ("exact, by 32 pairs", ordered(n, 32, usize::MAX)),
        ("64 buckets by 256 pairs", ordered(n, 256, 64)),
    ];
    let mut t = vec![Vec::new(); orders.len()];
    let mut check = 0.0;
    for _ in 0..reps {
        for (v, (_, u)) in t.iter_mut().zip(&orders) {
            #[cfg(target_arch = "x86_64")]
            let (dt, x) = if _core::real::has_avx2_fma() && std::is_x86_feature_detected!("bmi2") {
                // SAFETY: the three features were just detected on this CPU.
                unsafe { floor_avx2(black_box(u)) }
            } else {
                floor(black_box(u))
            };
            #[cfg(not(target_arch = "x86_64"))]
            let (dt, x) = floor(black_box(u));
            v.push(dt / n as f64 * 1e9);
            check += x;
        }
    }
    println!("ln, sqrt, sin and cos of four pairs, ns per period, median (min) of {reps}:");
    for (mut v, (name, _)) in t.into_iter().zip(&orders) {
        v.sort_by(f64::total_cmp);
        println!("  {name}: {:.1} ({:.1})", v[v.len() / 2], v[0]);
    }
    println!("  [{check:.3}]");
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let kind = args.get(1).map(String::as_str).unwrap_or("pbc");
    let reps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(21);
    if kind == "order" {
        order(reps.max(1));
        return;
    }
    let reps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(21);
    let rate: f64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(100.0);
    let (a, b) = ([0.5, 0.5, FRAC_PI_4], [1.5, 1.5, FRAC_PI_4]);
    let traj = rest_to_rest_tour(&[a, b], &[10.0, 30.0]).expect("valid plan");
    let p = Params::default();
    match kind {
        "pbc" => {
            let c = Passivity::new(p, traj, [1.0; 4], [10.0, 10.0, 2.0]).expect("gains");
            report("pbc", &c, reps.max(1), rate);
        }
        _ => {
            let c = Flatness::new(p, traj, [[16.0, 32.0, 24.0, 8.0]; 3], [0.0; 4]).expect("gains");
            report("flatness", &c, reps.max(1), rate);
        }
    }
}
