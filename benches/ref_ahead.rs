//! The one-trajectory loop's schedules of the references evaluated ahead, alternated in one
//! process so that a noisy machine treats them alike (`ref_ahead <pbc|flatness> [reps]
//! [steps]`): without pieces (`Controller::REF_PIECES = false`) four stage times at once every
//! two steps or one at a time after the second and the fourth stage of every step
//! (`Controller::REF_AHEAD_FOUR`), and the law's own schedule (in pieces where in motion),
//! also with the sin and cos of theta2 computed the other way (`Controller::SINCOS_AHEAD`).
//!
//! The paper scenario (40,000 steps of 1 ms, metrics only; with `REC=1` in the environment,
//! every step recorded instead), or its first `steps`; prints the median and the minimum wall time per RK4 step of
//! each schedule over `reps` alternations (default 21), and the law's own choice.

use std::f64::consts::FRAC_PI_4;
use std::time::Instant;

use _core::control::{Controller, Flatness, LoopState, Passivity, GAIN_LEN, REF_PIECE_COUNT};
use _core::disturbance::Disturbance;
use _core::metrics::{Metrics, Outcome};
use _core::sim::{run, MetricsAcc, Options, Recorder};
use _core::trajectory::rest_to_rest_tour;
use _core::Params;

/// [`Schedule`]'s `FOUR`: the references outside the pieces one at a time, four at once, or
/// as the law has it.
const ONE: u8 = 0;
const FOUR_AT_ONCE: u8 = 1;
const OWN: u8 = 2;

/// `C` with the schedule `FOUR` ([`ONE`], [`FOUR_AT_ONCE`], [`OWN`]), in the law's pieces
/// where in motion or not (`PIECES`), its sin and cos of theta2 computed the other way
/// (`Controller::SINCOS_AHEAD`) or not (`FLIP`): everything else forwarded.
struct Schedule<'a, C, const FOUR: u8, const PIECES: bool, const FLIP: bool>(&'a C);

impl<C: Controller, const FOUR: u8, const PIECES: bool, const FLIP: bool> Controller
    for Schedule<'_, C, FOUR, PIECES, FLIP>
{
    type State = C::State;
    type Ref = C::Ref;
    const REF_AHEAD_FOUR: bool = if FOUR == OWN {
        C::REF_AHEAD_FOUR
    } else {
        FOUR == FOUR_AT_ONCE
    };
    const REF_PIECES: bool = PIECES && C::REF_PIECES;
    const SINCOS_AHEAD: bool = C::SINCOS_AHEAD != FLIP;
    const WIDE_LANES: bool = C::WIDE_LANES;
    const WIDE_LANES_AVX2: bool = C::WIDE_LANES_AVX2;
    const WIDE_LANES_AVX2_SAMPLED: bool = C::WIDE_LANES_AVX2_SAMPLED;
    _core::forward_controller!(C, 0);
    fn gains(&self) -> [f64; GAIN_LEN] {
        self.0.gains()
    }
}

/// Wall seconds of one run (metrics only), and its metrics (so the run cannot be elided).
fn timed<C: Controller>(c: &C, p: &Params, opts: &Options) -> (f64, [f64; Metrics::COUNT]) {
    let x0 = [0.4, 0.4, 0.6, 0.6, 0.0, 0.0, 0.0, 0.0];
    let t0 = Instant::now();
    if std::env::var_os("REC").is_some() {
        let mut rec = Recorder::new(opts, 1, C::State::DIM == 12).unwrap();
        let out = run(c, p, &Disturbance::none(), &x0, opts, &mut rec);
        let dt = t0.elapsed().as_secs_f64();
        let mut m = [0.0; Metrics::COUNT];
        m[0] = rec.q[rec.q.len() - 1];
        assert!(matches!(out, Outcome::Completed));
        return (dt, m);
    }
    let mut acc = MetricsAcc::new(opts.dt, opts.settle_band);
    let out = run(c, p, &Disturbance::none(), &x0, opts, &mut acc);
    let m = acc.finish(out);
    let dt = t0.elapsed().as_secs_f64();
    assert!(matches!(out, Outcome::Completed), "{out:?}");
    (dt, m.to_array())
}

fn ab<C: Controller>(name: &str, c: &C, reps: usize, opts: &Options) {
    let p = *c.params();
    let (four, one) = (
        Schedule::<C, FOUR_AT_ONCE, false, false>(c),
        Schedule::<C, ONE, false, false>(c),
    );
    let with_pieces = C::REF_PIECES;
    let flipped = Schedule::<C, OWN, true, true>(c);
    let (mut a, mut b, mut d, mut f) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut check = 0.0;
    for _ in 0..reps {
        let (ta, ma) = timed(&four, &p, opts);
        let (tb, mb) = timed(&one, &p, opts);
        assert_eq!(
            ma.map(f64::to_bits),
            mb.map(f64::to_bits),
            "the schedules differ"
        );
        if with_pieces {
            let (td, md) = timed(c, &p, opts);
            assert_eq!(
                ma.map(f64::to_bits),
                md.map(f64::to_bits),
                "the pieces differ"
            );
            d.push(td);
        }
        let (tf, mf) = timed(&flipped, &p, opts);
        assert_eq!(
            ma.map(f64::to_bits),
            mf.map(f64::to_bits),
            "the sin/cos schedules differ"
        );
        f.push(tf);
        a.push(ta);
        b.push(tb);
        check += ma[0];
    }
    let ns = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let per = 1e9 / opts.n_steps as f64;
        (v[v.len() / 2] * per, v[0] * per)
    };
    let ((am, a0), (bm, b0)) = (ns(&mut a), ns(&mut b));
    let outside = if C::REF_AHEAD_FOUR {
        "four at once"
    } else {
        "one at a time"
    };
    let (fm, f0) = ns(&mut f);
    let own_sc = if C::SINCOS_AHEAD {
        "one stage ahead"
    } else {
        "at the stage"
    };
    let flip =
        format!(
        "; with sin/cos of theta2 the other way {fm:.1} (min {f0:.1}): other / own ({own_sc}) = \
         {:.3}",
        fm / if with_pieces { ns(&mut d).0 } else if C::REF_AHEAD_FOUR { am } else { bm }
    );
    let own = if with_pieces {
        let (dm, d0) = ns(&mut d);
        format!(
            "the law's own, {REF_PIECE_COUNT} pieces where in motion and {outside} elsewhere, \
             {dm:.1} (min {d0:.1}): four at once / own = {:.3}, one at a time / own = {:.3}",
            am / dm,
            bm / dm,
        )
    } else {
        format!("the law's own: {outside}")
    };
    println!(
        "{name}: four at once {am:.1} ns/step (min {a0:.1}), one at a time {bm:.1} (min {b0:.1}): \
         one at a time / four at once = {:.3} (medians); {own}{flip} [{check:.3}]",
        bm / am,
    );
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let kind = args.get(1).map(String::as_str).unwrap_or("flatness");
    let reps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(21);
    let steps: u64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(40_000);
    let (a, b) = ([0.5, 0.5, FRAC_PI_4], [1.5, 1.5, FRAC_PI_4]);
    let traj = rest_to_rest_tour(&[a, b], &[10.0, 30.0]).expect("valid plan");
    let p = Params::default();
    let opts = Options::new(1e-3, steps.max(1), 1e6).expect("valid options");
    match kind {
        "pbc" => {
            let c = Passivity::new(p, traj, [1.0; 4], [10.0, 10.0, 2.0]).expect("gains");
            ab("pbc", &c, reps.max(1), &opts);
        }
        _ => {
            let c = Flatness::new(p, traj, [[16.0, 32.0, 24.0, 8.0]; 3], [0.0; 4]).expect("gains");
            ab("flatness", &c, reps.max(1), &opts);
        }
    }
}
