//! A fixed run of the paper scenario for instruction counting:
//! `paper_run <pbc|flatness> <steps> [scalar|lanes|lanes4|lanes8|record|sampled|sampled_metrics]`
//! (the batch modes run eight samples through the named kernel; `record`:
//! one trajectory recorded at every step, as `ppr_rs.simulate` does; `sampled`: the same through
//! the sampled-data loop at 1 kHz with sensor noise, a one-period delay, input limits and an
//! actuator lag, its command and measurement recorded too; `sampled_metrics`: that loop with
//! metrics only, as one Monte-Carlo sample runs it; a rate right after `sampled` (`sampled100`,
//! `sampled100_metrics`) runs that loop at that many Hz; a `_qnoise` or `_quiet` suffix (before
//! `_metrics`) keeps the noise on the positions only, or none; `batch_hw<rate>`: the eight samples
//! through the batch's sampled-data lanes kernel at `rate` Hz with that hardware model and a
//! one-period delay, `batch_quiet<rate>` the same without the noise, `batch4_`/`batch8_` forcing
//! four or eight lanes). Prints the metrics so the work cannot be
//! optimised away. Used by `benches/callgrind.sh`. A fourth argument `reps` repeats the run and
//! prints the median wall time per RK4 step (per trajectory) to stderr; with several modes
//! separated by commas, the modes alternate run after run in the one process.

use std::f64::consts::FRAC_PI_4;

use _core::batch::{run_batch, samples, Kernel};
use _core::control::{Flatness, Passivity};
use _core::disturbance::Disturbance;
use _core::sampled::{run_sampled, IoRecorder, Sampling, HARDWARE_LEN};
use _core::sim::{run, MetricsAcc, Options, Recorder};
use _core::trajectory::rest_to_rest_tour;
use _core::Params;

/// Samples of the batch modes.
const SAMPLES: usize = 8;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let kind = args.get(1).map(String::as_str).unwrap_or("pbc");
    let steps: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(40_000);
    let modes: Vec<&str> = args
        .get(3)
        .map(String::as_str)
        .unwrap_or("scalar")
        .split(',')
        .collect();
    let reps: usize = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(1);
    // Several modes alternate, run after run, in this one process.
    let mut times = vec![Vec::with_capacity(reps.max(1)); modes.len()];
    for _ in 0..reps.max(1) {
        for (mode, t) in modes.iter().zip(&mut times) {
            let t0 = std::time::Instant::now();
            once(kind, steps, mode);
            t.push(t0.elapsed().as_secs_f64());
        }
    }
    if reps > 1 {
        for (mode, t) in modes.iter().zip(&mut times) {
            t.sort_by(f64::total_cmp);
            let per = if matches!(*mode, "scalar" | "lanes" | "lanes4" | "lanes8")
                || mode.starts_with("batch")
            {
                SAMPLES as f64
            } else {
                1.0
            };
            let ns = |t: f64| t / (per * steps as f64) * 1e9;
            eprintln!(
                "{kind} {mode}: {:.1} ns per RK4 step (median of {reps}), min {:.1}",
                ns(t[reps / 2]),
                ns(t[0])
            );
        }
    }
}

fn once(kind: &str, steps: u64, mode: &str) {
    let kernel = match mode {
        "lanes" => Kernel::Lanes,
        "lanes4" => Kernel::Lanes4,
        "lanes8" => Kernel::Lanes8,
        _ => Kernel::Scalar,
    };
    let (a, b) = ([0.5, 0.5, FRAC_PI_4], [1.5, 1.5, FRAC_PI_4]);
    let traj = rest_to_rest_tour(&[a, b], &[10.0, 30.0]).expect("valid plan");
    let p = Params::default();
    // The same samples for every kernel: one group of eight lanes, or two of four.
    let plants: Vec<f64> = (0..SAMPLES).flat_map(|_| p.to_array()).collect();
    let x0: Vec<f64> = (0..SAMPLES)
        .flat_map(|i| [0.4 + 0.01 * i as f64, 0.4, 0.6, 0.6, 0.0, 0.0, 0.0, 0.0])
        .collect();
    let s = samples(&plants, &x0, None).expect("valid samples");
    let opts = Options::new(1e-3, steps.max(1), 1e6).expect("valid options");
    if let Some(rest) = mode.strip_prefix("sampled") {
        // An optional control rate [Hz] first (`sampled100_metrics`), 1 kHz without one.
        let digits = rest
            .find(|ch: char| !ch.is_ascii_digit())
            .unwrap_or(rest.len());
        let rate: f64 = if digits == 0 {
            1000.0
        } else {
            rest[..digits].parse().expect("a control rate [Hz]")
        };
        let rest = &rest[digits..];
        let noise = if rest.starts_with("_quiet") {
            0
        } else if rest.starts_with("_qnoise") {
            4
        } else {
            8
        };
        sampled(kind, rate, !rest.ends_with("_metrics"), noise, traj, &opts);
        return;
    }
    if mode == "record" {
        let x0 = [0.4, 0.4, 0.6, 0.6, 0.0, 0.0, 0.0, 0.0];
        let none = Disturbance::none();
        let n = match kind {
            "flatness" => {
                let ctl =
                    Flatness::new(p, traj, [[16.0, 32.0, 24.0, 8.0]; 3], [0.0; 4]).expect("gains");
                let mut rec = Recorder::new(&opts, 1, true).expect("recorder");
                run(&ctl, &p, &none, &x0, &opts, &mut rec);
                rec.q[rec.q.len() - 1]
            }
            _ => {
                let ctl = Passivity::new(p, traj, [1.0; 4], [10.0, 10.0, 2.0]).expect("gains");
                let mut rec = Recorder::new(&opts, 1, false).expect("recorder");
                run(&ctl, &p, &none, &x0, &opts, &mut rec);
                rec.q[rec.q.len() - 1]
            }
        };
        println!("{n}");
        return;
    }
    // The batch modes: the eight samples through the sampled-data lanes kernel.
    let (kernel, s) = match mode.strip_prefix("batch") {
        Some(rest) => {
            let (kernel, rest) = match rest.split_once('_') {
                Some(("4", r)) => (Kernel::Lanes4, r),
                Some(("8", r)) => (Kernel::Lanes8, r),
                Some(("", r)) => (Kernel::Lanes, r),
                _ => panic!("batch[4|8]_hw<rate> or batch[4|8]_quiet<rate>"),
            };
            let (noise, rate) = match rest.strip_prefix("hw") {
                Some(r) => (8, r),
                None => (
                    0,
                    rest.strip_prefix("quiet")
                        .expect("batch_hw<rate> or batch_quiet<rate>"),
                ),
            };
            let rate: f64 = rate.parse().expect("a control rate [Hz]");
            let mut s = s;
            let hw: Vec<f64> = (0..SAMPLES).flat_map(|_| hardware(noise)).collect();
            let per = (1.0 / (rate * opts.dt)).round() as u64;
            _core::batch::with_sampling(&mut s, &hw, per, rate, 1, 3, 0).expect("valid sampling");
            (kernel, s)
        }
        None => (kernel, s),
    };
    let m = match kind {
        "flatness" => {
            let ctl =
                Flatness::new(p, traj, [[16.0, 32.0, 24.0, 8.0]; 3], [0.0; 4]).expect("gains");
            run_batch(&ctl, &s, &opts, 1, kernel)
        }
        _ => {
            let ctl = Passivity::new(p, traj, [1.0; 4], [10.0, 10.0, 2.0]).expect("gains");
            run_batch(&ctl, &s, &opts, 1, kernel)
        }
    }
    .expect("batch");
    println!("{:?}", m[0].to_array());
}

/// The sampled-data loop at `rate` Hz with noise on `channels` channels, a one-period delay,
/// limits and a 20 ms lag; `record`: every step kept with its command and measurement.
fn sampled(
    kind: &str,
    rate: f64,
    record: bool,
    channels: usize,
    traj: _core::trajectory::Trajectory,
    opts: &Options,
) {
    let p = Params::default();
    let x0 = [0.4, 0.4, 0.6, 0.6, 0.0, 0.0, 0.0, 0.0];
    let none = Disturbance::none();
    let per = (1.0 / (rate * opts.dt)).round() as u64;
    let smp = Sampling::from_slice(per, rate, 1, &hardware(channels), 3).expect("valid sampling");
    macro_rules! go {
        ($ctl:expr, $ext:expr) => {{
            let ctl = $ctl;
            if record {
                let mut rec = IoRecorder::new(opts, 1, $ext).expect("recorder");
                run_sampled(&ctl, &p, &none, &x0, opts, &smp, 0, &mut rec).expect("run");
                let (u_cmd, _, _) = rec.take_io();
                println!(
                    "{} {}",
                    rec.rec.q[rec.rec.q.len() - 1],
                    u_cmd[u_cmd.len() - 1]
                );
            } else {
                let mut acc = MetricsAcc::new(opts.dt, opts.settle_band);
                let out = run_sampled(&ctl, &p, &none, &x0, opts, &smp, 0, &mut acc).expect("run");
                println!("{:?}", acc.finish(out).to_array());
            }
        }};
    }
    match kind {
        "flatness" => go!(
            Flatness::new(p, traj, [[16.0, 32.0, 24.0, 8.0]; 3], [0.0; 4]).expect("gains"),
            true
        ),
        _ => go!(
            Passivity::new(p, traj, [1.0; 4], [10.0, 10.0, 2.0]).expect("gains"),
            false
        ),
    }
}

/// The hardware model of the sampled modes: noise on the first `channels` of the eight
/// measured channels, quantised positions, limits and a 20 ms lag.
fn hardware(channels: usize) -> [f64; HARDWARE_LEN] {
    let mut hw = [0.0; HARDWARE_LEN];
    hw[..4].copy_from_slice(&[1e-3, 1e-3, 2e-3, 2e-3]);
    hw[4..8].copy_from_slice(&[1e-2, 1e-2, 2e-2, 2e-2]);
    hw[channels..8].fill(0.0);
    hw[8..12].copy_from_slice(&[1e-4, 1e-4, 1e-3, 1e-3]);
    hw[13..16].copy_from_slice(&[5.0, 5.0, 2.0]);
    hw[16] = 0.02;
    hw
}
