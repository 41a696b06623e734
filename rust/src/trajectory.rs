//! Piecewise-polynomial plans for the flat outputs (xB, yB, theta2).
//!
//! On segment k, `breaks[k] <= t < breaks[k+1]`, output i is `sum_j c[k][i][j] g^j` with
//! `g = (t - breaks[k]) / T_k`, `T_k = breaks[k+1] - breaks[k]`. Before `breaks[0]` the plan holds
//! its start value, after `breaks[last]` its goal, with zero derivatives.

use crate::error::{Error, Result};
use crate::real::{array_of, Real, F4};

/// Highest derivative the core evaluates.
pub const ORDER: usize = 4;
/// Largest number of coefficients per segment.
pub const MAX_COEFFS: usize = 16;

/// Derivatives 0..=4 of (xB, yB, theta2): `flat[k][i]` is the k-th derivative of output i.
pub type Flat = [[f64; 3]; ORDER + 1];

/// Lanes of one Horner row: (ORDER + 1) * 3 = 15 chains, padded to 16 for SIMD.
const LANES: usize = 16;

/// How many leading lanes of the top rows of a segment's table can be non-zero, from the top
/// row down: the chain of order d has zeros in its top d rows, and lanes 0-3 hold orders 0, 0,
/// 0, 1; 4-7: 1, 1, 2, 2; 8-11: 2, 3, 3, 3; 12-15: 4, 4, 4 and the padding.
const TOP_WIDTHS: [usize; 4] = [4, 8, 12, 12];

/// One row of Horner's rule: `acc = acc * g + row`, lane by lane.
#[inline(always)]
fn horner_row(acc: &mut [f64], row: &[f64], g: f64) {
    for (a, c) in acc.iter_mut().zip(row) {
        *a = *a * g + c;
    }
}

/// Horner's rule over a segment's `rows` for the chains `first..first + acc.len()`, the times
/// across the lanes of [`F4`] (each coefficient broadcast), the top rows on the chains that can
/// be non-zero there ([`TOP_WIDTHS`]), as [`Trajectory::eval`] runs them.
#[inline(always)]
fn horner_lanes(acc: &mut [F4], rows: &[[f64; LANES]], first: usize, g: F4) {
    let n = rows.len();
    let mut full = n;
    if n > TOP_WIDTHS.len() {
        for (i, &w) in TOP_WIDTHS.iter().enumerate() {
            let row = &rows[n - 1 - i][first..];
            let live = w.saturating_sub(first).min(acc.len());
            for (a, &c) in acc[..live].iter_mut().zip(row) {
                *a = *a * g + F4::splat(c);
            }
        }
        full = n - TOP_WIDTHS.len();
    }
    for row in rows[..full].iter().rev() {
        for (a, &c) in acc.iter_mut().zip(&row[first..]) {
            *a = *a * g + F4::splat(c);
        }
    }
}

/// A validated piecewise-polynomial plan with derivative tables precomputed.
#[derive(Clone, Debug)]
pub struct Trajectory {
    breaks: Vec<f64>,
    ncoef: usize,
    /// `[seg * ncoef + j][order * 3 + output]`: coefficient of g^j in the order-th time
    /// derivative, so all 15 Horner chains advance together.
    table: Vec<[f64; LANES]>,
    start: [f64; 3],
    goal: [f64; 3],
}

impl Trajectory {
    /// Build from `breaks` (nseg + 1, strictly increasing, finite) and `coeffs`
    /// (nseg * 3 * ncoef, row-major `[seg][output][j]`).
    pub fn new(breaks: &[f64], coeffs: &[f64], ncoef: usize) -> Result<Self> {
        if breaks.len() < 2 {
            return Err(Error::invalid("breaks", "need at least two times"));
        }
        if breaks.iter().any(|b| !b.is_finite()) {
            return Err(Error::invalid("breaks", "must be finite"));
        }
        if breaks.windows(2).any(|w| w[1] <= w[0]) {
            return Err(Error::invalid(
                "breaks",
                "must be strictly increasing (t1 > t0)",
            ));
        }
        if ncoef == 0 || ncoef > MAX_COEFFS {
            return Err(Error::invalid(
                "coeffs",
                format!("need 1..={MAX_COEFFS} coefficients per segment"),
            ));
        }
        let nseg = breaks.len() - 1;
        if coeffs.len() != nseg * 3 * ncoef {
            return Err(Error::invalid(
                "coeffs",
                format!(
                    "expected {} values ({nseg} x 3 x {ncoef}), got {}",
                    nseg * 3 * ncoef,
                    coeffs.len()
                ),
            ));
        }
        if coeffs.iter().any(|c| !c.is_finite()) {
            return Err(Error::invalid("coeffs", "must be finite"));
        }
        let mut table = vec![[0.0; LANES]; nseg * ncoef];
        for k in 0..nseg {
            let inv_t = 1.0 / (breaks[k + 1] - breaks[k]);
            for d in 0..=ORDER {
                let scale = inv_t.powi(d as i32);
                for i in 0..3 {
                    for j in d..ncoef {
                        // d-th derivative of g^j is j!/(j-d)! g^(j-d), times (1/T)^d by the chain rule.
                        let fall: f64 = ((j - d + 1)..=j).map(|v| v as f64).product();
                        table[k * ncoef + (j - d)][d * 3 + i] =
                            fall * scale * coeffs[(k * 3 + i) * ncoef + j];
                    }
                }
            }
        }
        let mut start = [0.0; 3];
        let mut goal = [0.0; 3];
        for i in 0..3 {
            start[i] = coeffs[i * ncoef];
            goal[i] = coeffs[((nseg - 1) * 3 + i) * ncoef..((nseg - 1) * 3 + i + 1) * ncoef]
                .iter()
                .sum();
        }
        Ok(Trajectory {
            breaks: breaks.to_vec(),
            ncoef,
            table,
            start,
            goal,
        })
    }

    /// Override the values held before the first and after the last break (they default to the
    /// polynomial's end values, which rounding can move by a few ulps).
    pub fn with_holds(mut self, start: [f64; 3], goal: [f64; 3]) -> Result<Self> {
        if start.iter().chain(goal.iter()).any(|v| !v.is_finite()) {
            return Err(Error::invalid("start", "held points must be finite"));
        }
        self.start = start;
        self.goal = goal;
        Ok(self)
    }

    /// A plan that holds `point` forever.
    pub fn constant(point: [f64; 3]) -> Self {
        let coeffs = [point[0], point[1], point[2]];
        Trajectory::new(&[0.0, 1.0], &coeffs, 1).expect("a constant plan is valid")
    }

    /// First and last break [s]: the plan rests outside `[t0, t1)`.
    #[inline]
    pub fn bounds(&self) -> (f64, f64) {
        (self.breaks[0], self.breaks[self.breaks.len() - 1])
    }

    /// What [`Trajectory::eval`] returns before the first break (`before`) or after the last.
    pub fn held(&self, before: bool) -> Flat {
        let mut out = [[0.0; 3]; ORDER + 1];
        out[0] = if before { self.start } else { self.goal };
        out
    }

    /// Number of segments.
    pub fn segments(&self) -> usize {
        self.breaks.len() - 1
    }

    /// The segment `k` with `breaks[k] <= t < breaks[k + 1]`, for `t` in motion
    /// (`breaks[0] <= t < breaks[last]`).
    #[inline(always)]
    fn segment(&self, t: f64) -> usize {
        let last = self.breaks.len() - 1;
        (self.breaks.partition_point(|&b| b <= t) - 1).min(last - 1)
    }

    /// Segment `k`'s rows of the table (`ncoef` of them, g^0 first).
    #[inline(always)]
    fn rows(&self, k: usize) -> &[[f64; LANES]] {
        &self.table[k * self.ncoef..(k + 1) * self.ncoef]
    }

    /// The local time `g` in [0, 1) of `t` in segment `k`.
    #[inline(always)]
    fn local_time(&self, k: usize, t: f64) -> f64 {
        (t - self.breaks[k]) / (self.breaks[k + 1] - self.breaks[k])
    }

    /// Flat outputs and their derivatives 0..=4 at time t (rest outside the breaks).
    #[inline(always)]
    pub fn eval(&self, t: f64) -> Flat {
        let mut out = [[0.0; 3]; ORDER + 1];
        let last = self.breaks.len() - 1;
        if t < self.breaks[0] {
            out[0] = self.start;
            return out;
        }
        if t >= self.breaks[last] {
            out[0] = self.goal;
            return out;
        }
        if t.is_nan() {
            return [[f64::NAN; 3]; ORDER + 1];
        }
        let k = self.segment(t);
        let g = self.local_time(k, t);
        let n = self.ncoef;
        let rows = self.rows(k);
        let mut acc = [0.0; LANES];
        // Horner's rule on the 15 chains at once. The d-th derivative has n - d coefficients,
        // so the top rows of the higher derivatives' chains are zeros: row n - 1 can be non-zero
        // in lanes 0..4 only (orders 0 and 1), n - 2 in 0..8, n - 3 and n - 4 in 0..12
        // (`TOP_WIDTHS`; lanes hold chain `order * 3 + output`). Those rows run on their lanes
        // alone: with g >= 0 the zeros would only have kept the accumulator at +0, so the
        // result is bitwise the full rule's.
        let mut full = n;
        if n > TOP_WIDTHS.len() {
            for (i, &w) in TOP_WIDTHS.iter().enumerate() {
                horner_row(&mut acc[..w], &rows[n - 1 - i][..w], g);
            }
            full = n - TOP_WIDTHS.len();
        }
        for row in rows[..full].iter().rev() {
            horner_row(&mut acc, row, g);
        }
        for (d, row) in out.iter_mut().enumerate() {
            row.copy_from_slice(&acc[d * 3..d * 3 + 3]);
        }
        out
    }

    /// [`Trajectory::eval`] at four times of one segment, time `j` in lane `j`:
    /// `out[order][output]`, bitwise `eval` at each time. `None` unless all four times are in
    /// motion (`t0 <= t < t1`) in the same segment.
    ///
    /// The 15 Horner chains run with the times across the lanes, each coefficient broadcast
    /// to all four: no per-time chain to wait for and no transposition of the results.
    #[inline(always)]
    pub fn eval_f4(&self, tt: &[f64; 4]) -> Option<[[F4; 3]; ORDER + 1]> {
        let mut w = self.eval_f4_start(tt)?;
        for piece in 0..F4_PIECES {
            self.eval_f4_piece(&mut w, piece);
        }
        Some(w.flat())
    }

    /// The orders 0..=2 alone of [`Trajectory::eval_f4`] (what the desired q takes):
    /// `out[order][output]`, bitwise `eval_f4`'s, from Horner's rule on their 9 chains (each
    /// chain runs on its own, so leaving the other 6 out changes no bit). `None` where
    /// `eval_f4` is.
    #[inline(always)]
    pub fn eval_f4_low(&self, tt: &[f64; 4]) -> Option<[[F4; 3]; 3]> {
        let w = self.eval_f4_start(tt)?;
        let mut acc = [F4::splat(0.0); 9];
        horner_lanes(&mut acc, self.rows(w.seg), 0, w.g);
        Some(array_of(|d| [acc[d * 3], acc[d * 3 + 1], acc[d * 3 + 2]]))
    }

    /// [`Trajectory::eval_f4`] in pieces, so that a caller may put other work between them
    /// (the one-trajectory loop its RK4 stages): the start (`None` where `eval_f4` is), then
    /// [`Trajectory::eval_f4_piece`] for the pieces `0..F4_PIECES` in order, then
    /// [`Lanes4::flat`].
    #[inline(always)]
    pub fn eval_f4_start(&self, tt: &[f64; 4]) -> Option<Lanes4> {
        let (t0, t1) = self.bounds();
        if !tt.iter().all(|&t| t >= t0 && t < t1) {
            return None;
        }
        let k = self.segment(tt[0]);
        if tt[1..].iter().any(|&t| self.segment(t) != k) {
            return None;
        }
        Some(Lanes4 {
            seg: k,
            g: F4(array_of(|j| self.local_time(k, tt[j]))),
            acc: [F4::splat(0.0); 3 * (ORDER + 1)],
        })
    }

    /// Piece `piece` (`< F4_PIECES`) of an evaluation begun by [`Trajectory::eval_f4_start`]:
    /// Horner's rule on the chains 0..8 (piece 0) or 8..15 (piece 1), each pass within the
    /// vector registers (one pass of 15 spilled accumulators to the stack).
    #[inline(always)]
    pub fn eval_f4_piece(&self, w: &mut Lanes4, piece: usize) {
        let rows = self.rows(w.seg);
        let (lo, hi) = w.acc.split_at_mut(8);
        if piece == 0 {
            horner_lanes(lo, rows, 0, w.g);
        } else {
            horner_lanes(hi, rows, 8, w.g);
        }
    }

    /// Whether a time of `ts` (ascending) may be in motion (`t0 <= t < t1`): `false` when none
    /// is, from the first and the last time alone.
    #[inline]
    pub fn may_move_within(&self, ts: &[f64]) -> bool {
        let (t0, t1) = self.bounds();
        match (ts.first(), ts.last()) {
            (Some(&first), Some(&last)) => last >= t0 && first < t1,
            _ => false,
        }
    }
}

/// Pieces of [`Trajectory::eval_f4_piece`].
pub const F4_PIECES: usize = 2;

/// A plan's evaluation at four times of one segment in progress
/// ([`Trajectory::eval_f4_start`]): the segment, the local times across the lanes and the 15
/// Horner accumulators.
#[derive(Clone, Copy, Debug, Default)]
pub struct Lanes4 {
    seg: usize,
    g: F4,
    acc: [F4; 3 * (ORDER + 1)],
}

impl Lanes4 {
    /// The derivatives `[order][output]` once every piece has run: `eval_f4`'s.
    #[inline(always)]
    pub fn flat(&self) -> [[F4; 3]; ORDER + 1] {
        array_of(|d| [self.acc[d * 3], self.acc[d * 3 + 1], self.acc[d * 3 + 2]])
    }
}

/// Coefficients g^0..g^10 of the paper's rest-to-rest step (Section 5, with the alternating signs
/// the print dropped): p(g) = g^5 (252 - 1050g + 1800g^2 - 1575g^3 + 700g^4 - 126g^5),
/// p'(g) = 1260 g^4 (1 - g)^5. The default step, as in the Python `plan.rest_to_rest`.
pub const PAPER_STEP: [f64; 11] = [
    0.0, 0.0, 0.0, 0.0, 0.0, 252.0, -1050.0, 1800.0, -1575.0, 700.0, -126.0,
];

/// Coefficients g^0..g^9 of the least-degree symmetric step
/// p(g) = 126g^5 - 420g^6 + 540g^7 - 315g^8 + 70g^9, p'(g) = 630 g^4 (1 - g)^4
/// (Python `profile="symmetric"`).
pub const SYMMETRIC_STEP: [f64; 10] = [0.0, 0.0, 0.0, 0.0, 0.0, 126.0, -420.0, 540.0, -315.0, 70.0];

/// The default rest-to-rest step ([`PAPER_STEP`]).
pub const REST_STEP: [f64; 11] = PAPER_STEP;

/// A tour through `points` (flat outputs) arriving at `times`, at rest at each point, with the
/// paper's step: the same plan as the Python `plan.waypoints` (`plan.rest_to_rest` for two
/// points).
pub fn rest_to_rest_tour(points: &[[f64; 3]], times: &[f64]) -> Result<Trajectory> {
    rest_to_rest_tour_with(points, times, &PAPER_STEP)
}

/// [`rest_to_rest_tour`] with another step polynomial `step` (coefficients of g^0, g^1, ...;
/// `step[0] = 0` and the coefficients summing to 1), e.g. [`SYMMETRIC_STEP`].
pub fn rest_to_rest_tour_with(
    points: &[[f64; 3]],
    times: &[f64],
    step: &[f64],
) -> Result<Trajectory> {
    if points.len() < 2 || points.len() != times.len() {
        return Err(Error::invalid(
            "points",
            "need at least two points, one time per point",
        ));
    }
    let mut c = Vec::new();
    for w in points.windows(2) {
        for (a, b) in w[0].iter().zip(&w[1]) {
            for (j, s) in step.iter().enumerate() {
                c.push(if j == 0 { *a } else { 0.0 } + (b - a) * s);
            }
        }
    }
    Trajectory::new(times, &c, step.len())?.with_holds(points[0], points[points.len() - 1])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rest_to_rest(a: [f64; 3], b: [f64; 3], t0: f64, t1: f64) -> Trajectory {
        rest_to_rest_tour(&[a, b], &[t0, t1]).unwrap()
    }

    fn holds_and_rests(tr: &Trajectory) {
        assert_eq!(tr.eval(0.0)[0], [0.5, 0.5, 0.7]);
        assert_eq!(tr.eval(31.0)[0], [1.5, 1.2, -0.3]);
        // Derivatives 1..4 vanish (to rounding) at both ends.
        for t in [10.0, 30.0 - 1e-12] {
            let f = tr.eval(t);
            for row in f.iter().skip(1) {
                for v in row {
                    assert!(v.abs() < 1e-9, "{v}");
                }
            }
        }
    }

    #[test]
    fn rest_to_rest_holds_and_reaches_goal() {
        let (a, b) = ([0.5, 0.5, 0.7], [1.5, 1.2, -0.3]);
        // The paper's step (the default): p(1/2) = 319/512.
        let tr = rest_to_rest(a, b, 10.0, 30.0);
        holds_and_rests(&tr);
        let mid = tr.eval(20.0);
        for i in 0..3 {
            assert!((mid[0][i] - (a[i] + (b[i] - a[i]) * 319.0 / 512.0)).abs() < 1e-12);
        }
        // The symmetric step: p(1/2) = 1/2.
        let tr = rest_to_rest_tour_with(&[a, b], &[10.0, 30.0], &SYMMETRIC_STEP).unwrap();
        holds_and_rests(&tr);
        let mid = tr.eval(20.0);
        for i in 0..3 {
            assert!((mid[0][i] - 0.5 * (a[i] + b[i])).abs() < 1e-12);
        }
    }

    #[test]
    fn steps_have_their_closed_form_derivatives() {
        // On [0, 1] with 0 -> 1, the first time derivative is p'(g) itself.
        let one = [[0.0; 3], [1.0; 3]];
        let paper = rest_to_rest_tour(&one, &[0.0, 1.0]).unwrap();
        let sym = rest_to_rest_tour_with(&one, &[0.0, 1.0], &SYMMETRIC_STEP).unwrap();
        assert_eq!(REST_STEP, PAPER_STEP);
        assert_eq!(PAPER_STEP.iter().sum::<f64>(), 1.0);
        assert_eq!(SYMMETRIC_STEP.iter().sum::<f64>(), 1.0);
        for k in 1..20 {
            let g = f64::from(k) / 20.0;
            let want_paper = 1260.0 * g.powi(4) * (1.0 - g).powi(5);
            let want_sym = 630.0 * g.powi(4) * (1.0 - g).powi(4);
            assert!((paper.eval(g)[1][0] - want_paper).abs() < 1e-12, "g={g}");
            assert!((sym.eval(g)[1][0] - want_sym).abs() < 1e-12, "g={g}");
        }
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let tr = rest_to_rest([0.0, 1.0, 2.0], [3.0, -1.0, 0.5], 1.0, 4.0);
        let h = 1e-5;
        for &t in &[1.3, 2.1, 3.7] {
            let f0 = tr.eval(t);
            let fp = tr.eval(t + h);
            let fm = tr.eval(t - h);
            for d in 0..ORDER {
                for i in 0..3 {
                    let fd = (fp[d][i] - fm[d][i]) / (2.0 * h);
                    let scale = 1.0 + f0[d + 1][i].abs();
                    assert!((fd - f0[d + 1][i]).abs() < 1e-5 * scale, "d={d} i={i}");
                }
            }
        }
    }

    #[test]
    fn segments_join_continuously() {
        // Two legs: breaks 0, 1, 3.
        let pts = [[0.0, 0.0, 0.0], [1.0, 2.0, 0.5], [-1.0, 0.0, 1.0]];
        let tr = rest_to_rest_tour(&pts, &[0.0, 1.0, 3.0]).unwrap();
        let a = tr.eval(1.0 - 1e-9);
        let b = tr.eval(1.0);
        for i in 0..3 {
            assert!((a[0][i] - b[0][i]).abs() < 1e-8);
            assert!((b[0][i] - pts[1][i]).abs() < 1e-14);
        }
        assert_eq!(tr.segments(), 2);
    }

    /// Horner's rule on every row of the table, zero rows included.
    fn eval_full_horner(tr: &Trajectory, t: f64) -> Flat {
        let k = tr.segment(t);
        let g = tr.local_time(k, t);
        let n = tr.ncoef;
        let mut acc = [0.0; LANES];
        for row in tr.table[k * n..(k + 1) * n].iter().rev() {
            for (a, c) in acc.iter_mut().zip(row) {
                *a = *a * g + c;
            }
        }
        std::array::from_fn(|d| [acc[d * 3], acc[d * 3 + 1], acc[d * 3 + 2]])
    }

    #[test]
    fn skipping_the_zero_rows_keeps_every_bit() {
        // Every degree the table takes, coefficients of both signs and zeros among them, times
        // at the breaks (g = 0), inside and just below the next break.
        for ncoef in 1..=MAX_COEFFS {
            let breaks = [0.5, 1.25, 4.0];
            let coeffs: Vec<f64> = (0..2 * 3 * ncoef)
                .map(|i| match i % 7 {
                    0 => 0.0,
                    3 => -0.0,
                    r => (r as f64 - 3.5) * (1.0 + 0.37 * i as f64),
                })
                .collect();
            let tr = Trajectory::new(&breaks, &coeffs, ncoef).unwrap();
            let mut ts = vec![0.5, 1.25, 1.25 - 1e-12, 4.0 - 1e-12];
            ts.extend((0..400).map(|i| 0.5 + 3.5 * f64::from(i) / 400.0));
            for t in ts {
                let (got, want) = (tr.eval(t), eval_full_horner(&tr, t));
                for d in 0..=ORDER {
                    for i in 0..3 {
                        assert_eq!(
                            got[d][i].to_bits(),
                            want[d][i].to_bits(),
                            "ncoef={ncoef} t={t} d={d} i={i}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn four_times_in_lanes_are_each_times_eval_bitwise() {
        // Every degree, three segments; groups inside one segment (at its start, g = 0, and
        // just below its end) give `eval`'s bits lane by lane; groups across a break, at rest,
        // past the end or with NaN give None.
        for ncoef in 1..=MAX_COEFFS {
            let breaks = [0.5, 1.25, 4.0, 4.5];
            let coeffs: Vec<f64> = (0..3 * 3 * ncoef)
                .map(|i| match i % 5 {
                    0 => -0.0,
                    r => (r as f64 - 2.5) * (1.0 + 0.31 * i as f64),
                })
                .collect();
            let tr = Trajectory::new(&breaks, &coeffs, ncoef).unwrap();
            let mut groups = vec![
                [0.5, 0.5 + 1e-12, 0.9, 1.25 - 1e-15],
                [1.25, 2.0, 3.0, 4.0 - 1e-12],
                [4.0, 4.1, 4.2, 4.5 - 1e-12],
            ];
            groups.extend((0..300).map(|i| {
                let t = 0.5 + 3.9 * f64::from(i) / 300.0;
                [t, t + 5e-4, t + 1e-3, t + 1.5e-3]
            }));
            let mut some = 0;
            for tt in groups {
                let seg = |t: f64| breaks.iter().rposition(|&b| b <= t);
                match tr.eval_f4(&tt) {
                    Some(got) => {
                        some += 1;
                        assert!(tt.iter().all(|&t| seg(t) == seg(tt[0])), "{tt:?}");
                        for (j, &t) in tt.iter().enumerate() {
                            let want = tr.eval(t);
                            for d in 0..=ORDER {
                                for i in 0..3 {
                                    assert_eq!(
                                        got[d][i].0[j].to_bits(),
                                        want[d][i].to_bits(),
                                        "ncoef={ncoef} t={t} d={d} i={i}"
                                    );
                                }
                            }
                        }
                    }
                    None => assert!(tt.iter().any(|&t| seg(t) != seg(tt[0])), "{tt:?}"),
                }
            }
            assert!(some > 280, "{some} groups in one segment");
            for tt in [
                [0.4, 0.6, 0.7, 0.8],
                [4.4, 4.49, 4.5, 4.6],
                [1.0, 1.1, f64::NAN, 1.2],
                [1.2, 1.25, 1.3, 1.4],
            ] {
                assert!(tr.eval_f4(&tt).is_none(), "{tt:?}");
            }
        }
    }

    #[test]
    fn rejects_bad_plans() {
        assert_eq!(
            rest_to_rest_tour(&[[0.0; 3]], &[0.0]).unwrap_err().field(),
            "points"
        );
        assert_eq!(
            rest_to_rest_tour(&[[0.0; 3]; 2], &[1.0, 0.5])
                .unwrap_err()
                .field(),
            "breaks"
        );
        assert_eq!(
            Trajectory::new(&[1.0, 1.0], &[0.0; 3], 1)
                .unwrap_err()
                .field(),
            "breaks"
        );
        assert_eq!(
            Trajectory::new(&[0.0, f64::NAN], &[0.0; 3], 1)
                .unwrap_err()
                .field(),
            "breaks"
        );
        assert_eq!(
            Trajectory::new(&[0.0, 1.0], &[0.0; 4], 1)
                .unwrap_err()
                .field(),
            "coeffs"
        );
        assert_eq!(
            Trajectory::new(&[0.0, 1.0], &[0.0, f64::INFINITY, 0.0], 1)
                .unwrap_err()
                .field(),
            "coeffs"
        );
    }
}
