//! A fixed run of the paper scenario for instruction counting:
//! `paper_run <pbc|flatness> <steps> [scalar|lanes|record]` (`record`: one trajectory recorded
//! at every step, as `ppr_rs.simulate` does). Prints the metrics so the work cannot be
//! optimised away. Used by `benches/callgrind.sh`.

use std::f64::consts::FRAC_PI_4;

use _core::batch::{run_batch, samples, Kernel};
use _core::control::{Flatness, Passivity};
use _core::disturbance::Disturbance;
use _core::sim::{run, Options, Recorder};
use _core::trajectory::rest_to_rest_tour;
use _core::Params;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let kind = args.get(1).map(String::as_str).unwrap_or("pbc");
    let steps: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(40_000);
    let mode = args.get(3).map(String::as_str).unwrap_or("scalar");
    let kernel = if mode == "lanes" {
        Kernel::Lanes
    } else {
        Kernel::Scalar
    };
    let (a, b) = ([0.5, 0.5, FRAC_PI_4], [1.5, 1.5, FRAC_PI_4]);
    let traj = rest_to_rest_tour(&[a, b], &[10.0, 30.0]).expect("valid plan");
    let p = Params::default();
    // Four samples, so both kernels do the same work (one lane group).
    let plants: Vec<f64> = (0..4).flat_map(|_| p.to_array()).collect();
    let x0: Vec<f64> = (0..4)
        .flat_map(|i| [0.4 + 0.01 * i as f64, 0.4, 0.6, 0.6, 0.0, 0.0, 0.0, 0.0])
        .collect();
    let s = samples(&plants, &x0, None).expect("valid samples");
    let opts = Options::new(1e-3, steps.max(1), 1e6).expect("valid options");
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
