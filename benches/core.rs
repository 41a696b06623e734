//! Criterion benches of the right-hand-side pieces and whole runs (`cargo bench`).

use std::f64::consts::FRAC_PI_4;
use std::hint::black_box;

use _core::control::{Controller, Flatness, Passivity};
use _core::disturbance::Disturbance;
use _core::flatness::{extension_inverse, flat_from_state, theta_d};
use _core::integrate::rk4_step;
use _core::model::{forward_dynamics, mass_matrix};
use _core::noise;
use _core::sim::{closed_loop, run, MetricsAcc, Options};
use _core::trajectory::rest_to_rest_tour;
use _core::{Params, Trajectory};
use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{SVector, Vector3, Vector4};

fn paper_plan() -> Trajectory {
    let (a, b) = ([0.5, 0.5, FRAC_PI_4], [1.5, 1.5, FRAC_PI_4]);
    rest_to_rest_tour(&[a, b], &[10.0, 30.0]).unwrap()
}

fn pieces(cr: &mut Criterion) {
    let p = Params::default();
    let q = Vector4::new(0.4, 0.4, 0.6, 0.7);
    let qd = Vector4::new(0.1, -0.2, 0.3, 0.4);
    let u = Vector3::new(0.3, -0.1, 0.05);
    let traj = paper_plan();
    let flat = traj.eval(17.0);
    cr.bench_function("model/mass_matrix", |b| {
        b.iter(|| mass_matrix(black_box(&p), black_box(&q)))
    });
    cr.bench_function("model/forward_dynamics", |b| {
        b.iter(|| forward_dynamics(black_box(&p), black_box(&q), black_box(&qd), black_box(&u)))
    });
    // Sensor noise of one control period and sample: the eight raw words (two Philox blocks),
    // and the eight normals (the words and four Box-Muller pairs through the platform's `log`
    // and `sincos`). The period advances, so nothing is hoisted.
    let mut period = 0u64;
    cr.bench_function("noise/words_8", |b| {
        b.iter(|| {
            period += 1;
            noise::raw_words(black_box(7), black_box(3), period)
        })
    });
    cr.bench_function("noise/normals_8", |b| {
        b.iter(|| {
            period += 1;
            noise::normals(black_box(7), black_box(3), period)
        })
    });
    cr.bench_function("reference/trajectory_eval", |b| {
        b.iter(|| traj.eval(black_box(17.0)))
    });
    cr.bench_function("reference/theta_d", |b| {
        b.iter(|| theta_d(black_box(&p), black_box(&flat)))
    });
    let ext = Vector4::new(0.1, 0.0, 0.2, 0.0);
    cr.bench_function("flatness/flat_from_state", |b| {
        b.iter(|| {
            flat_from_state(
                black_box(&p),
                black_box(&q),
                black_box(&qd),
                black_box(&ext),
                0.6,
                0.8,
            )
        })
    });
    cr.bench_function("flatness/extension_inverse", |b| {
        b.iter(|| extension_inverse(black_box(&p), black_box(&flat), 0.6, 0.8))
    });
    let pbc = Passivity::new(p, traj.clone(), [1.0; 4], [10.0, 10.0, 2.0]).unwrap();
    let fl = Flatness::new(p, traj, [[16.0, 32.0, 24.0, 8.0]; 3], [0.0; 4]).unwrap();
    let z8 = SVector::<f64, 8>::from_column_slice(&[0.4, 0.4, 0.6, 0.7, 0.1, -0.2, 0.3, 0.4]);
    let z12 = fl.initial(&[0.4, 0.4, 0.6, 0.7, 0.1, -0.2, 0.3, 0.4]);
    cr.bench_function("control/pbc", |b| {
        b.iter(|| pbc.eval(black_box(17.0), black_box(&z8)))
    });
    cr.bench_function("control/flatness", |b| {
        b.iter(|| fl.eval(black_box(17.0), black_box(&z12)))
    });
    let none = Disturbance::none();
    cr.bench_function("rk4_step/pbc", |b| {
        let mut f = |t: f64, z: &SVector<f64, 8>| closed_loop(&pbc, &p, &none, t, z).0;
        b.iter(|| rk4_step(&mut f, black_box(17.0), black_box(&z8), 1e-3))
    });
    cr.bench_function("rk4_step/flatness", |b| {
        let mut f = |t: f64, z: &SVector<f64, 12>| closed_loop(&fl, &p, &none, t, z).0;
        b.iter(|| rk4_step(&mut f, black_box(17.0), black_box(&z12), 1e-3))
    });
}

fn runs(cr: &mut Criterion) {
    let p = Params::default();
    let traj = paper_plan();
    let pbc = Passivity::new(p, traj.clone(), [1.0; 4], [10.0, 10.0, 2.0]).unwrap();
    let fl = Flatness::new(p, traj, [[16.0, 32.0, 24.0, 8.0]; 3], [0.0; 4]).unwrap();
    let opts = Options::new(1e-3, 40_000, 1e6).unwrap();
    let x0 = [0.4, 0.4, 0.6, 0.6, 0.0, 0.0, 0.0, 0.0];
    let mut g = cr.benchmark_group("paper_40s_metrics");
    g.sample_size(20);
    g.bench_function("pbc", |b| {
        b.iter(|| {
            let mut acc = MetricsAcc::new(1e-3, opts.settle_band);
            let out = run(
                &pbc,
                &p,
                &Disturbance::none(),
                black_box(&x0),
                &opts,
                &mut acc,
            );
            acc.finish(out)
        })
    });
    g.bench_function("flatness", |b| {
        b.iter(|| {
            let mut acc = MetricsAcc::new(1e-3, opts.settle_band);
            let out = run(
                &fl,
                &p,
                &Disturbance::none(),
                black_box(&x0),
                &opts,
                &mut acc,
            );
            acc.finish(out)
        })
    });
    g.finish();
}

/// The latency of one dependent floating-point addition and multiplication on this CPU: 1,000
/// of each in a chain (each needs the one before, so nothing overlaps), the time per operation
/// being the time over 1,000. The one-trajectory loop's RK4 stages are such a chain.
fn latency(cr: &mut Criterion) {
    cr.bench_function("latency/1000_dependent_adds", |b| {
        b.iter(|| {
            let (mut x, y) = (black_box(1.0_f64), black_box(1e-300_f64));
            for _ in 0..1000 {
                x += y;
            }
            x
        })
    });
    cr.bench_function("latency/1000_dependent_muls", |b| {
        b.iter(|| {
            let (mut x, m) = (black_box(1.0_f64), black_box(1.000_000_000_1_f64));
            for _ in 0..1000 {
                x *= m;
            }
            x
        })
    });
    cr.bench_function("latency/1000_dependent_mul_add_pairs", |b| {
        b.iter(|| {
            let (mut x, m, y) = (
                black_box(1.0_f64),
                black_box(1.000_000_000_1_f64),
                black_box(1e-300_f64),
            );
            for _ in 0..1000 {
                x = x * m + y;
            }
            x
        })
    });
}

/// The references of one block of 64 steps in motion (128 stage times) evaluated together, as
/// the one-trajectory loop evaluates them ahead, in the loop's AVX2 build when the CPU has it:
/// what the reference costs per stage time on its own, throughput and not a chain's latency.
fn reference_blocks(cr: &mut Criterion) {
    let p = Params::default();
    let traj = paper_plan();
    let pbc = Passivity::new(p, traj.clone(), [1.0; 4], [10.0, 10.0, 2.0]).unwrap();
    let fl = Flatness::new(p, traj, [[16.0, 32.0, 24.0, 8.0]; 3], [0.0; 4]).unwrap();
    let ts: Vec<f64> = (0..128).map(|i| 15.0 + 5e-4 * i as f64).collect();
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn block_avx2<C: Controller>(c: &C, ts: &[f64], out: &mut [C::Ref]) {
        c.reference_block(ts, out)
    }
    fn any<C: Controller>(c: &C, ts: &[f64], out: &mut [C::Ref]) {
        #[cfg(target_arch = "x86_64")]
        if _core::real::has_avx2_fma() {
            // SAFETY: the CPU has AVX2 and FMA, checked just above.
            return unsafe { block_avx2(c, ts, out) };
        }
        c.reference_block(ts, out)
    }
    let mut out_p = vec![pbc.reference(0.0); 128];
    cr.bench_function("reference/pbc_block_128_times", |b| {
        b.iter(|| any(&pbc, black_box(&ts), &mut out_p))
    });
    let mut out_f = vec![fl.reference(0.0); 128];
    cr.bench_function("reference/flatness_block_128_times", |b| {
        b.iter(|| any(&fl, black_box(&ts), &mut out_f))
    });
}

/// The sampled-data loop's noise with several steps per period: the normals of one sample's
/// 64 coming periods drawn at once (`noise::normals_sorted_into`, all four pairs, in the loop's
/// AVX2 build when the CPU has it), beside its floor: the same 256 pairs' `ln`, `sqrt` and
/// `sin`/`cos` of the platform alone (`noise::normal_pair`), on the same uniforms prepared
/// outside the timing and in exact ascending order of angle. Their difference is what the
/// generator, the conversions and the sorting add to the library's calls, whose bits the
/// results keep.
fn noise_blocks(cr: &mut Criterion) {
    const N: usize = noise::MAX_STREAMS;
    type Block = [[f64; noise::CHANNELS]; N];
    #[inline(always)]
    fn any(periods: &[u64; N], out: &mut Block, scratch: &mut noise::SortScratch) {
        let pairs = noise::ALL_PAIRS;
        noise::normals_sorted_into(&[7; N], &[3; N], periods, &[true; N], pairs, out, scratch)
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma,bmi2")]
    unsafe fn sorted_avx2(periods: &[u64; N], out: &mut Block, scratch: &mut noise::SortScratch) {
        any(periods, out, scratch)
    }
    fn sorted(periods: &[u64; N], out: &mut Block, scratch: &mut noise::SortScratch) {
        #[cfg(target_arch = "x86_64")]
        if _core::real::has_avx2_fma() && std::is_x86_feature_detected!("bmi2") {
            // SAFETY: the three features were just detected on this CPU.
            return unsafe { sorted_avx2(periods, out, scratch) };
        }
        any(periods, out, scratch)
    }
    let mut first = 0u64;
    let mut out = [[0.0; noise::CHANNELS]; N];
    let mut scratch = noise::SortScratch::default();
    cr.bench_function("noise/sorted_64_periods", |b| {
        b.iter(|| {
            first += N as u64;
            sorted(
                &std::array::from_fn(|k| first + k as u64),
                &mut out,
                &mut scratch,
            );
            out[0][0]
        })
    });
    // The uniforms of Box-Muller (`noise::uniforms`) for the next 64 periods, by angle.
    let uniforms = |first: u64| -> Vec<(f64, f64)> {
        let mut v: Vec<(f64, f64)> = (0..N as u64)
            .flat_map(|k| {
                let w = noise::raw_words(7, 3, first + k);
                (0..4).map(move |p| noise::uniforms(w[2 * p], w[2 * p + 1]))
            })
            .collect();
        v.sort_by(|a, b| a.1.total_cmp(&b.1));
        v
    };
    cr.bench_function("noise/libm_floor_64_periods", |b| {
        b.iter_batched(
            || {
                first += N as u64;
                uniforms(first)
            },
            |u| {
                let mut out = [(0.0, 0.0); 4 * N];
                for (o, &(u1, u2)) in out.iter_mut().zip(&u) {
                    *o = noise::normal_pair(u1, u2);
                }
                out
            },
            criterion::BatchSize::SmallInput,
        )
    });
}

criterion_group!(
    benches,
    pieces,
    runs,
    latency,
    reference_blocks,
    noise_blocks
);
criterion_main!(benches);
