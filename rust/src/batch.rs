//! Many independent closed-loop runs in parallel (rayon), metrics accumulated on the fly.
//!
//! Each sample is computed alone and written to its own index, so results are bitwise
//! identical whatever the thread count or the chunking.

use rayon::prelude::*;

use crate::control::Controller;
use crate::disturbance::{Disturbance, PER_INPUT};
use crate::error::{Error, Result};
use crate::params::Params;
use crate::sim::{run, Metrics, MetricsAcc, Options};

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
    (0..n)
        .map(|i| {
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
            Ok(Sample {
                plant,
                x0: xi,
                dist: d,
            })
        })
        .collect()
}

/// Metrics of one sample.
pub fn run_one<C: Controller>(ctrl: &C, s: &Sample, opts: &Options) -> Metrics {
    let mut acc = MetricsAcc::new(opts.dt);
    let out = run(ctrl, &s.plant, &s.dist, &s.x0, opts, &mut acc);
    acc.finish(out)
}

/// Metrics of every sample, computed on `threads` worker threads (1 = the calling thread).
pub fn run_batch<C: Controller>(
    ctrl: &C,
    samples: &[Sample],
    opts: &Options,
    threads: usize,
) -> Result<Vec<Metrics>> {
    if threads == 0 {
        return Err(Error::invalid("threads", "must be >= 1"));
    }
    if threads == 1 {
        return Ok(samples.iter().map(|s| run_one(ctrl, s, opts)).collect());
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| Error::invalid("threads", format!("could not start a thread pool: {e}")))?;
    Ok(pool.install(|| {
        samples
            .par_iter()
            .with_min_len(1)
            .map(|s| run_one(ctrl, s, opts))
            .collect()
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::Passivity;
    use crate::trajectory::Trajectory;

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
        let a = run_batch(&c, &s, &opts, 1).unwrap();
        let b = run_batch(&c, &s, &opts, 2).unwrap();
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(
                x.to_array().map(f64::to_bits),
                y.to_array().map(f64::to_bits)
            );
        }
        assert!(a[0].rms_error != a[6].rms_error);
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
