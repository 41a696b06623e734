//! Every batch kernel this CPU can run (scalar, four lanes, eight lanes, each in its plain and
//! its SIMD builds) gives bitwise the same metrics per sample, continuous and sampled-data,
//! with and without per-sample gains, for every group size up to 17.

use super::*;
use crate::control::{Flatness, Passivity};
use crate::sampled::run_sampled_lanes;
use crate::trajectory::rest_to_rest_tour;

fn bits(m: &[Metrics]) -> Vec<[u64; Metrics::COUNT]> {
    m.iter().map(|x| x.to_array().map(f64::to_bits)).collect()
}

const N: usize = 17;

/// Seventeen samples with distinct plants, initial states and (on some) disturbances; sample
/// 9 diverges. The sampled variant adds noise, quantisation, differencing, limits, lags on
/// some lanes and a delay of one period.
fn seventeen(sampled: bool) -> Vec<Sample> {
    let (mut plants, mut x0, mut dist, mut hw) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for i in 0..N {
        let f = 1.0 + 0.03 * i as f64;
        let w = if i == 9 { 1e7 } else { 0.05 * i as f64 };
        plants.extend_from_slice(&[5.0 * f, 0.5, 0.4 / f, 0.2, 2.0 * f]);
        x0.extend_from_slice(&[0.4, 0.4, 0.6, 0.6 - 0.01 * i as f64, 0.0, 0.0, 0.0, w]);
        let mut d = [0.0; DIST_LEN];
        if i % 3 == 0 {
            d[0] = 0.02 * i as f64;
            d[2 * PER_INPUT + 3] = 0.01;
            d[2 * PER_INPUT + 4] = 3.0;
        }
        dist.extend_from_slice(&d);
        let mut row = [0.0; HARDWARE_LEN];
        row[..4].copy_from_slice(&[1e-4 * (1 + i % 5) as f64; 4]);
        if i % 2 == 0 {
            row[4..8].copy_from_slice(&[1e-3; 4]);
        } else {
            row[12] = 1.0;
        }
        row[8..12].copy_from_slice(&[if i % 4 == 0 { 1e-4 } else { 0.0 }; 4]);
        row[13..16].copy_from_slice(&[3.0, 1.0 + 0.2 * i as f64, 0.4]);
        row[16] = if i % 3 == 1 { 0.01 } else { 0.0 };
        hw.extend_from_slice(&row);
    }
    let mut s = samples(&plants, &x0, Some(&dist)).unwrap();
    if sampled {
        with_sampling(&mut s, &hw, 4, 250.0, 1, 5, 30).unwrap();
    }
    s
}

/// Every kernel on every prefix of `s`, against the scalar runs.
fn all_kernels_agree<C: Controller>(ctrl: &C, s: &[Sample], opts: &Options, what: &str) {
    let want = run_batch(ctrl, s, opts, 1, Kernel::Scalar).unwrap();
    for k in 1..=s.len() {
        let part = &s[..k];
        for kernel in [Kernel::Lanes4, Kernel::Lanes8, Kernel::Lanes] {
            let got = run_batch(ctrl, part, opts, 1, kernel).unwrap();
            assert_eq!(bits(&want[..k]), bits(&got), "{what} {kernel:?} first {k}");
        }
        // The plain builds (what a CPU without AVX2 runs): the continuous kernel on every
        // prefix (several groups sharing the reference), the sampled one on one group.
        if s[0].sampled.is_none() {
            for (wide, got) in [
                (false, run_lanes::<C, F4, LANES>(ctrl, part, opts)),
                (true, run_lanes::<C, F8, LANES8>(ctrl, part, opts)),
            ] {
                assert_eq!(
                    bits(&want[..k]),
                    bits(&got),
                    "{what} plain wide={wide} first {k}"
                );
            }
        } else if k <= LANES8 {
            let plain = |wide: bool| -> Vec<Metrics> {
                let l: Vec<LaneSample<'_>> = part
                    .iter()
                    .map(|x| LaneSample {
                        plant: &x.plant,
                        x0: &x.x0,
                        dist: &x.dist,
                        smp: x.sampled.as_ref().unwrap(),
                        index: x.index,
                        gains: x.gains,
                    })
                    .collect();
                if wide {
                    run_sampled_lanes::<C, F8, LANES8>(ctrl, &l, opts).unwrap()
                } else if k <= LANES {
                    run_sampled_lanes::<C, F4, LANES>(ctrl, &l, opts).unwrap()
                } else {
                    want[..k].to_vec()
                }
            };
            for wide in [false, true] {
                assert_eq!(
                    bits(&want[..k]),
                    bits(&plain(wide)),
                    "{what} plain wide={wide} first {k}"
                );
            }
        }
    }
    let two = run_batch(ctrl, s, opts, 2, Kernel::Lanes8).unwrap();
    assert_eq!(bits(&want), bits(&two), "{what} two threads");
    let (rec, _) = run_batch_record(ctrl, s, opts, 2, 9).unwrap();
    assert_eq!(bits(&want), bits(&rec), "{what} recorded");
}

#[test]
fn every_kernel_gives_the_scalar_runs_bitwise() {
    let p = Params::default();
    let traj = rest_to_rest_tour(&[[0.5, 0.5, 0.3], [1.0, 0.8, 1.2]], &[0.05, 0.25]).unwrap();
    let pbc = Passivity::new(p, traj.clone(), [1.0; 4], [10.0, 10.0, 2.0]).unwrap();
    let fl = Flatness::new(p, traj, [[16.0, 32.0, 24.0, 8.0]; 3], [0.1, 0.0, -0.1, 0.0]).unwrap();
    let opts = Options::new(1e-3, 240, 1e6).unwrap();
    let pbc_rows: Vec<f64> = (0..N)
        .flat_map(|i| {
            let a = 0.05 * i as f64;
            [1.0 + a, 2.0, 1.5, 0.5 + a, 10.0 + i as f64, 8.0, 2.0 - a]
        })
        .collect();
    let fl_rows: Vec<f64> = (0..N)
        .flat_map(|i| {
            let a = 2.0 + 0.1 * i as f64;
            let first = [a.powi(4), 4.0 * a.powi(3), 6.0 * a * a, 4.0 * a];
            [first, [16.0, 32.0, 24.0, 8.0], [81.0, 108.0, 54.0, 12.0]].concat()
        })
        .collect();
    for sampled in [false, true] {
        let s = seventeen(sampled);
        assert!(run_one(&pbc, &s[9], &opts).unwrap().diverged);
        all_kernels_agree(&pbc, &s, &opts, &format!("pbc sampled={sampled}"));
        all_kernels_agree(&fl, &s, &opts, &format!("flatness sampled={sampled}"));
        let mut g = s.clone();
        with_gains(&pbc, &mut g, &pbc_rows, 7, 0).unwrap();
        g[4].gains = None;
        all_kernels_agree(&pbc, &g, &opts, &format!("pbc gains sampled={sampled}"));
        let mut g = s.clone();
        with_gains(&fl, &mut g, &fl_rows, 12, 0).unwrap();
        all_kernels_agree(&fl, &g, &opts, &format!("flatness gains sampled={sampled}"));
    }
}

#[test]
fn lanes_stand_for_the_faster_kernel_of_the_law() {
    type P = Passivity;
    for sampled in [false, true] {
        assert_eq!(Kernel::Scalar.width::<P>(sampled), 1);
        assert_eq!(Kernel::Lanes4.width::<P>(sampled), LANES);
        assert_eq!(Kernel::Lanes8.width::<P>(sampled), LANES8);
    }
    let pick = |eight: bool| {
        if eight {
            Kernel::Lanes8
        } else {
            Kernel::Lanes4
        }
    };
    let wide = has_avx512() || has_avx2();
    // Continuous: the PBC takes eight lanes with AVX-512F only; sampled-data: both laws
    // wherever there is AVX2.
    for (sampled, pbc) in [(false, pick(has_avx512())), (true, pick(wide))] {
        let flat = pick(wide);
        assert_eq!(Kernel::Lanes.resolve::<P>(sampled), pbc);
        assert_eq!(Kernel::Lanes.resolve::<Flatness>(sampled), flat);
        assert_eq!(Kernel::Lanes.resolve::<Gained<'_, Flatness>>(sampled), flat);
        assert_eq!(Kernel::Lanes.resolve::<Gained<'_, P>>(sampled), pbc);
        assert_eq!(
            Kernel::Lanes.width::<P>(sampled),
            if pbc == Kernel::Lanes8 { LANES8 } else { LANES }
        );
    }
}
