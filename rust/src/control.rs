//! The two control laws: the passivity-based controller (3.2) and the flatness-based dynamic
//! feedback linearization (Proposition 4.1), each evaluated with its own model parameters.

use nalgebra::{SVector, Vector3, Vector4};

use crate::error::{Error, Result};
use crate::flatness::{
    desired_q, desired_q_th, extension_inverse_g, flat_from_state_g, theta_d0_g, theta_d_g,
    ThetaConsts,
};
use crate::model::Consts;
use crate::params::Params;
use crate::real::{array_of, sin_cos, Pack, Real, F4, LANES};
use crate::trajectory::{Flat, Lanes4, Trajectory};

/// Every entry of `z` of magnitude at most `bound`. The bound is capped at the largest float,
/// so that an infinite bound admits no infinity, and NaN fails every comparison: one comparison
/// per entry and no early exit, so that the loops' checks compile without a branch per entry.
#[inline(always)]
pub fn within(z: &[f64], bound: f64) -> bool {
    let bound = bound.min(f64::MAX);
    z.iter().fold(true, |ok, v| ok & (v.abs() <= bound))
}

/// [`within`] for `N` states in SIMD lanes, coordinate-major (`z[c]` holds coordinate `c` of
/// every lane): lane `i`'s flag is `within` of lane `i`'s entries, the comparisons running on
/// all lanes at once.
#[inline(always)]
pub fn lanes_within<L: Pack<N>, const N: usize>(z: &[L], bound: f64) -> [bool; N] {
    let bound = bound.min(f64::MAX);
    let mut ok = [true; N];
    for v in z {
        for (w, x) in ok.iter_mut().zip(v.lanes()) {
            *w &= x.abs() <= bound;
        }
    }
    ok
}

/// Closed-loop state of a controller: the plant state (q, qd) plus any controller states.
pub trait LoopState:
    Copy + std::ops::Add<Output = Self> + std::ops::Mul<f64, Output = Self> + Send + Sync
{
    /// Number of entries.
    const DIM: usize;
    /// Generalized coordinates.
    fn q(&self) -> Vector4<f64>;
    /// Their rates.
    fn qd(&self) -> Vector4<f64>;
    /// Dynamic-extension state (zeros when there is none).
    fn ext(&self) -> Vector4<f64>;
    /// Build from the parts (ext ignored when there is no extension).
    fn from_parts(q: &Vector4<f64>, qd: &Vector4<f64>, ext: &Vector4<f64>) -> Self;
    /// Every entry finite and of magnitude at most `bound`.
    fn within(&self, bound: f64) -> bool;
    /// The entries as a slice.
    fn as_slice(&self) -> &[f64];
}

macro_rules! loop_state {
    ($n:literal, $has_ext:literal) => {
        impl LoopState for SVector<f64, $n> {
            const DIM: usize = $n;
            #[inline]
            fn q(&self) -> Vector4<f64> {
                self.fixed_rows::<4>(0).into_owned()
            }
            #[inline]
            fn qd(&self) -> Vector4<f64> {
                self.fixed_rows::<4>(4).into_owned()
            }
            #[inline]
            fn ext(&self) -> Vector4<f64> {
                if $has_ext {
                    self.fixed_rows::<4>(4 * ($n / 4 - 1)).into_owned()
                } else {
                    Vector4::zeros()
                }
            }
            #[inline]
            fn from_parts(q: &Vector4<f64>, qd: &Vector4<f64>, ext: &Vector4<f64>) -> Self {
                let mut z = Self::zeros();
                z.fixed_rows_mut::<4>(0).copy_from(q);
                z.fixed_rows_mut::<4>(4).copy_from(qd);
                if $has_ext {
                    z.fixed_rows_mut::<4>(4 * ($n / 4 - 1)).copy_from(ext);
                }
                z
            }
            #[inline(always)]
            fn within(&self, bound: f64) -> bool {
                $crate::control::within(self.as_slice(), bound)
            }
            #[inline]
            fn as_slice(&self) -> &[f64] {
                nalgebra::Matrix::as_slice(self)
            }
        }
    };
}
loop_state!(8, false);
loop_state!(12, true);

/// What a control law returns at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControlEval {
    /// Applied inputs (F1, F2, T).
    pub u: Vector3<f64>,
    /// Rates of the controller's own states (dynamic extension), zeros when none.
    pub ext_dot: Vector4<f64>,
    /// The desired q at this instant.
    pub q_ref: Vector4<f64>,
}

/// Length of a packed gain vector: a passivity-based controller uses the first 7 (`lam`, then
/// `kv`), a flatness-based one all 12 (`beta` row-major), the layout of the Python
/// `controller.gains()`.
pub const GAIN_LEN: usize = 12;

/// A feedback law evaluated along the closed loop.
///
/// The law is split into its time-only part ([`Controller::reference`], the plan and what the
/// flatness map makes of it) and its state-dependent part ([`Controller::law`]), so that RK4
/// can evaluate the reference once per distinct time: stages 2 and 3 share `t + h/2`, and stage
/// 4's time is the next step's first. The state-dependent part is written over any [`Real`]
/// (one trajectory, or four in SIMD lanes sharing the reference), and so are its gains
/// ([`Controller::law_with`]), so that lanes may carry different gains.
pub trait Controller: Sync {
    /// Closed-loop state type.
    type State: LoopState;
    /// What the law needs from the plan at one time.
    type Ref: Copy;
    /// Whether the batch's default lanes kernel runs eight lanes for this law on CPUs with
    /// AVX-512F (measured faster for both laws of this crate), four otherwise.
    const WIDE_LANES: bool = false;
    /// Whether it also runs eight lanes, as two AVX2 vectors, on CPUs with AVX2 but not
    /// AVX-512F (measured faster for the flatness law on a Zen 3; not for the PBC).
    const WIDE_LANES_AVX2: bool = false;
    /// The same for the batch's sampled-data mode (measured faster with eight lanes for both
    /// laws on a Zen 3, though the PBC's continuous loop is not).
    const WIDE_LANES_AVX2_SAMPLED: bool = Self::WIDE_LANES_AVX2;
    /// How the one-trajectory loop evaluates the references ahead outside the pieces of
    /// [`Controller::REF_PIECES`]: four stage times at once every two steps
    /// ([`Controller::reference_block`]; `true`), or one at a time, after the second and the
    /// fourth stage of every step (`false`); and the one-trajectory
    /// sampled-data loop its grid points' references: a block of them at once (`true`) or
    /// each at its grid point (`false`). Either way bitwise the same references; which is
    /// faster depends on the law (measured: at once for the PBC, one at a time for the
    /// flatness law).
    const REF_AHEAD_FOUR: bool = true;
    /// Whether the one-trajectory loop splits the references of four stage times where they
    /// may be in motion into [`REF_PIECE_COUNT`] pieces ([`Controller::reference_piece`]):
    /// four stage times every two steps, a piece after the second and after the fourth RK4
    /// stage of each, short runs of independent work that the CPU overlaps with the RK4 chain
    /// better than the whole block at once every two steps or one time at a time (measured for
    /// both laws). Where the references are copies of the held ones, and with `false`, the
    /// loop keeps [`Controller::REF_AHEAD_FOUR`]'s schedule.
    const REF_PIECES: bool = false;
    /// Whether the one-trajectory loop computes the sin and cos of each RK4 stage's theta2 one
    /// stage ahead, as soon as that theta2 is known (it is the step's plus a multiple of the
    /// stage before's theta2'), so that the CPU overlaps them with the stage before's law
    /// instead of starting the stage's law on them; or at the stage (`false`). Bitwise the
    /// same either way; measured faster for the flatness law, slower for the PBC.
    const SINCOS_AHEAD: bool = false;
    /// The controller's own model.
    fn params(&self) -> &Params;
    /// The constants of [`Controller::params`] with which the law computes terms of the plant's
    /// own equations (`None`: it does not, the default). A run whose plant has these constants
    /// bit for bit and no disturbance integrates its plant with this very copy, so that the
    /// compiler computes what the law and the plant both compute once ([`crate::sim::run`]).
    /// The flatness law solves (2.2)'s block for the flat outputs' second derivatives, the
    /// plant's accelerations of the nominal model; the PBC shares only a few products with the
    /// plant and measured no faster that way, so it keeps the default.
    #[inline(always)]
    fn model_consts(&self) -> Option<&Consts<f64>> {
        None
    }
    /// The closed-loop initial state from the plant's `x0 = [q, qd]`.
    fn initial(&self, x0: &[f64; 8]) -> Self::State;
    /// The time-only part of the law at `t`.
    fn reference(&self, t: f64) -> Self::Ref;
    /// [`Controller::reference`] at every time of `ts` into `out` (as long as `ts`), bitwise
    /// the same; a law may evaluate several times at once (SIMD lanes across time).
    #[inline(always)]
    fn reference_block(&self, ts: &[f64], out: &mut [Self::Ref]) {
        for (r, &t) in out.iter_mut().zip(ts) {
            *r = self.reference(t);
        }
    }
    /// Piece `piece` (`0..REF_PIECE_COUNT`, called in order) of [`Controller::reference_block`] at
    /// the four times `ts` into `out` (four long), `work` carrying what one piece leaves to the
    /// next: once the last piece has run, `out` holds `reference_block`'s references bitwise.
    /// The default evaluates them all in piece 0.
    #[inline(always)]
    fn reference_piece(
        &self,
        ts: &[f64; LANES],
        out: &mut [Self::Ref],
        _work: &mut RefPieces,
        piece: usize,
    ) {
        if piece == 0 {
            self.reference_block(ts, out);
        }
    }
    /// Whether a reference at the times `ts` (ascending) may need more than a copy (a time in
    /// the plan's motion): where not, the one-trajectory loop evaluates them at once, without
    /// pieces, whose mere presence in the loop measured a few per cent dearer at rest. The
    /// default: `true`.
    #[inline]
    fn reference_may_move(&self, _ts: &[f64]) -> bool {
        true
    }
    /// The desired q in a reference.
    fn q_ref(r: &Self::Ref) -> Vector4<f64>;
    /// The desired q ([`Controller::q_ref`] of [`Controller::reference`]) at every time of
    /// `ts` into `out` (as long as `ts`), bitwise the same: for a loop that wants the desired q
    /// at times where the law does not run (the sampled-data loop's grid points between its
    /// sampling instants), a law may evaluate only what q takes. The default: the whole
    /// reference, one time at a time.
    #[inline(always)]
    fn q_ref_block(&self, ts: &[f64], out: &mut [Vector4<f64>]) {
        for (q, &t) in out.iter_mut().zip(ts) {
            *q = Self::q_ref(&self.reference(t));
        }
    }
    /// The law with the packed gains `g` (see [`GAIN_LEN`]) at closed-loop state
    /// `z = [q, qd, ext]` (ext zero without an extension) given the reference and
    /// `(s, c)` = (sin, cos) of theta2: `(u, ext_dot)`.
    fn law_with<T: Real>(
        &self,
        g: &[T; GAIN_LEN],
        r: &Self::Ref,
        z: &[T; 12],
        s: T,
        c: T,
    ) -> ([T; 3], [T; 4]);
    /// The controller's own packed gains (zeros for a law without gains).
    fn gains(&self) -> [f64; GAIN_LEN] {
        [0.0; GAIN_LEN]
    }
    /// How many leading entries of a packed gain vector the law uses (0: it has no gains).
    fn gain_len(&self) -> usize {
        0
    }
    /// Check packed gains by the constructor's rules (field `gains`).
    fn check_gains(&self, _g: &[f64; GAIN_LEN]) -> Result<()> {
        Err(Error::invalid("gains", "this control law has no gains"))
    }
    /// [`Controller::law_with`] the controller's own gains.
    #[inline(always)]
    fn law<T: Real>(&self, r: &Self::Ref, z: &[T; 12], s: T, c: T) -> ([T; 3], [T; 4]) {
        let mut g = [T::splat(0.0); GAIN_LEN];
        for (gi, &v) in g.iter_mut().zip(&self.gains()) {
            *gi = T::splat(v);
        }
        self.law_with(&g, r, z, s, c)
    }
    /// The law at state `z` given the reference and `(sin theta2, cos theta2)` of `z`.
    #[inline(always)]
    fn eval_ref(&self, r: &Self::Ref, z: &Self::State, s: f64, c: f64) -> ControlEval {
        let mut zz = [0.0; 12];
        zz[..Self::State::DIM].copy_from_slice(z.as_slice());
        let (u, ext_dot) = self.law(r, &zz, s, c);
        ControlEval {
            u: Vector3::from(u),
            ext_dot: Vector4::from(ext_dot),
            q_ref: Self::q_ref(r),
        }
    }
    /// The control law at time `t` and closed-loop state `z`.
    #[inline]
    fn eval(&self, t: f64, z: &Self::State) -> ControlEval {
        let (s, c) = sin_cos(z.q()[3]);
        self.eval_ref(&self.reference(t), z, s, c)
    }
}

/// The plan's flat derivatives and theta_d (4.2) with its two derivatives at four times `tt`,
/// the four evaluations of (4.2) sharing SIMD lanes (the same IEEE operations per time as
/// [`desired_q`]), and so the plan's when all four times are in one segment in motion
/// ([`Trajectory::eval_f4`]; one time after the other otherwise); `None` when no time is in
/// motion (`t0 <= t < t1`). Entries of held times are meaningless.
#[inline(always)]
fn flat4(
    traj: &Trajectory,
    k: &ThetaConsts<f64>,
    tt: &[f64; LANES],
) -> Option<([Flat; LANES], [[f64; 3]; LANES])> {
    let (t0, t1) = traj.bounds();
    if !tt.iter().any(|&t| t >= t0 && t < t1) {
        return None;
    }
    let (f, fl) = match traj.eval_f4(tt) {
        Some(fl) => {
            let f: [Flat; LANES] = array_of(|j| lane_of(&fl, j));
            (f, fl)
        }
        None => {
            let mut f = [[[0.0; 3]; 5]; LANES];
            for j in 0..LANES {
                f[j] = traj.eval(tt[j]);
            }
            let mut fl = [[F4::default(); 3]; 5];
            for d in 0..5 {
                for o in 0..3 {
                    for (j, fj) in f.iter().enumerate() {
                        fl[d][o].0[j] = fj[d][o];
                    }
                }
            }
            (f, fl)
        }
    };
    let (s, c) = fl[0][2].sin_cos();
    let th = theta_d_g(&k.splat::<F4>(), &fl, s, c);
    let mut out = [[0.0; 3]; LANES];
    for (j, o) in out.iter_mut().enumerate() {
        *o = [th[0].0[j], th[1].0[j], th[2].0[j]];
    }
    Some((f, out))
}

/// Lane `j` of the plan's flat derivatives at four times. Written with [`array_of`], always
/// inlined, as every array built on these paths: `std::array::from_fn` and an array's `map` were
/// left out of line in the extension's build, a call per use that copied the arrays through
/// memory without the SIMD build's instructions.
#[inline(always)]
fn lane_of(fl: &[[F4; 3]; 5], j: usize) -> Flat {
    array_of(|d| array_of(|o| fl[d][o].0[j]))
}

/// Pieces of [`Controller::REF_PIECES`]: two in each of two RK4 steps.
pub const REF_PIECE_COUNT: usize = 4;

/// What the pieces of [`Controller::reference_piece`] pass on: the plan at the four times in
/// progress (`None`: evaluated at once, or not begun) and theta_d (4.2) with its two
/// derivatives across the lanes.
#[derive(Clone, Copy, Debug, Default)]
pub struct RefPieces {
    plan: Option<Lanes4>,
    th: [F4; 3],
}

/// Piece `piece` of a law's references at the four times `ts` ([`Controller::reference_piece`]
/// for [`REF_PIECE_COUNT`] pieces): 0, the plan's start and its chains 0..8
/// ([`Trajectory::eval_f4_piece`]), or `block` (every reference at once) where
/// [`Trajectory::eval_f4_start`] declines (a time at rest or in another segment); 1, the chains
/// 8..15; 2, theta_d (4.2) and its derivatives across the lanes; 3, the four references, `of`
/// each time's flat derivatives and theta_d: `flat4`'s operations, so `block`'s bitwise.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn reference_piece4<R>(
    traj: &Trajectory,
    params: &Params,
    ts: &[f64; LANES],
    out: &mut [R],
    work: &mut RefPieces,
    piece: usize,
    block: impl FnOnce(&[f64; LANES], &mut [R]),
    of: impl Fn(&Flat, &[f64; 3]) -> R,
) {
    if piece == 0 {
        work.plan = traj.eval_f4_start(ts);
        if work.plan.is_none() {
            block(ts, out);
            return;
        }
    }
    let Some(plan) = work.plan.as_mut() else {
        return;
    };
    match piece {
        0 | 1 => traj.eval_f4_piece(plan, piece),
        2 => {
            let fl = plan.flat();
            let (s, c) = fl[0][2].sin_cos();
            let k = ThetaConsts::new(params).splat::<F4>();
            work.th = theta_d_g(&k, &fl, s, c);
        }
        _ => {
            let fl = plan.flat();
            for (j, r) in out.iter_mut().enumerate().take(LANES) {
                *r = of(&lane_of(&fl, j), &array_of(|i| work.th[i].0[j]));
            }
        }
    }
}

/// The held reference of a time outside the motion, `None` in motion.
#[inline(always)]
fn held_of<R: Copy>(traj: &Trajectory, held: &[R; 2], t: f64) -> Option<R> {
    let (t0, t1) = traj.bounds();
    if t < t0 {
        Some(held[0])
    } else if t >= t1 {
        Some(held[1])
    } else {
        None
    }
}

/// The desired q (4.2) at every time of `ts` into `out` for a law whose `q_ref` is
/// `desired_q_th(f, th)[0]` ([`desired_q`]'s): four times at once where they are in motion in
/// one segment, from the plan's orders 0..=2 ([`Trajectory::eval_f4_low`]) and theta_d alone
/// ([`theta_d0_g`]), the same operations per time as the whole reference's, so bitwise its q;
/// `one` (the whole reference's q) at the other times. Its loop over the fours is the two laws'
/// `reference_block`'s written out again: one helper for the three measured slower in the
/// sampled-data loop (docs/benchmarks.md, "One helper for the blocks of four times").
#[inline(always)]
pub(crate) fn desired_q_block(
    traj: &Trajectory,
    params: &Params,
    ts: &[f64],
    out: &mut [Vector4<f64>],
    one: impl Fn(f64) -> Vector4<f64>,
) {
    let k = ThetaConsts::new(params).splat::<F4>();
    let n = ts.len().min(out.len());
    let mut i = 0;
    while i + LANES <= n {
        let tt = [ts[i], ts[i + 1], ts[i + 2], ts[i + 3]];
        match traj.eval_f4_low(&tt) {
            Some(f) => {
                let (s, c) = f[0][2].sin_cos();
                let th = theta_d0_g(&k, &f, s, c);
                for (j, q) in out[i..i + LANES].iter_mut().enumerate() {
                    *q = Vector4::new(f[0][0].0[j], f[0][1].0[j], th.0[j], f[0][2].0[j]);
                }
            }
            None => {
                for (q, &t) in out[i..i + LANES].iter_mut().zip(&tt) {
                    *q = one(t);
                }
            }
        }
        i += LANES;
    }
    for (q, &t) in out[i..n].iter_mut().zip(&ts[i..n]) {
        *q = one(t);
    }
}

/// The [`Controller`] methods of a wrapper around the controller `self.$inner` of type `$c`,
/// forwarded: every method but [`Controller::gains`] and the trait's provided compositions
/// (`law`, `eval_ref`, `eval`), which the wrapper states or inherits, and the associated types
/// and constants, which it states. One list for every wrapper, so that a method the trait gains
/// is forwarded by all of them at once.
#[doc(hidden)]
#[macro_export]
macro_rules! forward_controller {
    ($c:ty, $inner:tt) => {
        fn params(&self) -> &$crate::Params {
            self.$inner.params()
        }
        #[inline(always)]
        fn model_consts(&self) -> Option<&$crate::model::Consts<f64>> {
            self.$inner.model_consts()
        }
        fn initial(&self, x0: &[f64; 8]) -> Self::State {
            self.$inner.initial(x0)
        }
        #[inline(always)]
        fn reference(&self, t: f64) -> Self::Ref {
            self.$inner.reference(t)
        }
        #[inline(always)]
        fn reference_block(&self, ts: &[f64], out: &mut [Self::Ref]) {
            self.$inner.reference_block(ts, out)
        }
        #[inline(always)]
        fn reference_piece(
            &self,
            ts: &[f64; $crate::real::LANES],
            out: &mut [Self::Ref],
            work: &mut $crate::control::RefPieces,
            piece: usize,
        ) {
            self.$inner.reference_piece(ts, out, work, piece)
        }
        fn reference_may_move(&self, ts: &[f64]) -> bool {
            self.$inner.reference_may_move(ts)
        }
        #[inline(always)]
        fn q_ref(r: &Self::Ref) -> $crate::nalgebra::Vector4<f64> {
            <$c as $crate::Controller>::q_ref(r)
        }
        #[inline(always)]
        fn q_ref_block(&self, ts: &[f64], out: &mut [$crate::nalgebra::Vector4<f64>]) {
            self.$inner.q_ref_block(ts, out)
        }
        #[inline(always)]
        fn law_with<T: $crate::real::Real>(
            &self,
            g: &[T; $crate::control::GAIN_LEN],
            r: &Self::Ref,
            z: &[T; 12],
            s: T,
            c: T,
        ) -> ([T; 3], [T; 4]) {
            self.$inner.law_with(g, r, z, s, c)
        }
        fn gain_len(&self) -> usize {
            self.$inner.gain_len()
        }
        fn check_gains(&self, g: &[f64; $crate::control::GAIN_LEN]) -> $crate::Result<()> {
            self.$inner.check_gains(g)
        }
    };
}

/// The passivity-based controller (3.2) with q_d from the flatness map (4.2).
#[derive(Clone, Debug)]
pub struct Passivity {
    params: Params,
    consts: Consts<f64>,
    traj: Trajectory,
    /// The reference while the plan rests before / after its motion.
    held: [[Vector4<f64>; 3]; 2],
    /// `[lam (4), kv (3), 0 (5)]`.
    gains: [f64; GAIN_LEN],
}

/// `lam` > 0 and `kv` >= 0, all finite.
fn check_pbc(lam: &[f64], kv: &[f64]) -> Result<()> {
    if !lam.iter().all(|v| v.is_finite() && *v > 0.0) {
        return Err(Error::invalid(
            "lam",
            format!("must be finite and > 0, got {lam:?}"),
        ));
    }
    if !kv.iter().all(|v| v.is_finite() && *v >= 0.0) {
        return Err(Error::invalid(
            "kv",
            format!("must be finite and >= 0, got {kv:?}"),
        ));
    }
    Ok(())
}

/// Each row of `beta` Hurwitz.
fn check_beta(beta: &[[f64; 4]; 3]) -> Result<()> {
    for row in beta {
        if !is_hurwitz(row) {
            return Err(Error::invalid(
                "beta",
                format!("{row:?} is not a Hurwitz set"),
            ));
        }
    }
    Ok(())
}

/// `beta` from packed gains.
fn beta_of(g: &[f64; GAIN_LEN]) -> [[f64; 4]; 3] {
    std::array::from_fn(|i| std::array::from_fn(|k| g[4 * i + k]))
}

/// A constructor's error as an error of packed gains.
fn as_gains(e: Error) -> Error {
    Error::invalid("gains", e.to_string())
}

impl Passivity {
    /// Validated construction: `lam` > 0, `kv` >= 0, all finite.
    pub fn new(params: Params, traj: Trajectory, lam: [f64; 4], kv: [f64; 3]) -> Result<Self> {
        check_pbc(&lam, &kv)?;
        let mut gains = [0.0; GAIN_LEN];
        gains[..4].copy_from_slice(&lam);
        gains[4..7].copy_from_slice(&kv);
        let held = [
            desired_q(&params, &traj.held(true)),
            desired_q(&params, &traj.held(false)),
        ];
        Ok(Passivity {
            params,
            consts: Consts::new(&params),
            traj,
            held,
            gains,
        })
    }

    /// The full generalized force Q of (3.2), its 4th (unapplied) component included, and
    /// s = qd - xi. Used to check the storage-function balance along the closed loop.
    pub fn full_law(
        &self,
        t: f64,
        q: &Vector4<f64>,
        qd: &Vector4<f64>,
    ) -> (Vector4<f64>, Vector4<f64>, Vector4<f64>) {
        let (s, c) = sin_cos(q[3]);
        let r = self.reference(t);
        let (big_q, s_v) = self.full_law_g(&self.gains, &r, &(*q).into(), &(*qd).into(), s, c);
        (Vector4::from(big_q), Vector4::from(s_v), r[0])
    }

    /// (3.2) with the packed gains `g` at `(q, qd)` for the desired `[q_d, qd_d, qdd_d]`:
    /// `(Q, s)`.
    #[inline(always)]
    fn full_law_g<T: Real>(
        &self,
        g: &[T; GAIN_LEN],
        r: &[Vector4<f64>; 3],
        q: &[T; 4],
        qd: &[T; 4],
        s: T,
        c: T,
    ) -> ([T; 4], [T; 4]) {
        let k = Consts::<T>::splat(&self.consts);
        let [q_d, qd_d, qdd_d] = *r;
        let mut xi = [T::splat(0.0); 4];
        let mut xid = [T::splat(0.0); 4];
        let mut s_v = [T::splat(0.0); 4];
        for i in 0..4 {
            let lam = g[i];
            // xi = qd_d - Lam e, xi' = qdd_d - Lam e', s = qd - xi.
            xi[i] = T::splat(qd_d[i]) - lam * (q[i] - T::splat(q_d[i]));
            xid[i] = T::splat(qdd_d[i]) - lam * (qd[i] - T::splat(qd_d[i]));
            s_v[i] = qd[i] - xi[i];
        }
        let (ml, a) = (k.ml, k.a);
        let kv = [g[4], g[5], g[6]];
        let spring = k.k * (q[2] - q[3]);
        // D xi' + C xi + K q - Kv s, row by row (C has only the fdot column in rows xB, yB).
        let big_q = [
            a * xid[0] - ml * s * xid[3] - ml * c * qd[3] * xi[3] - kv[0] * s_v[0],
            a * xid[1] + ml * c * xid[3] - ml * s * qd[3] * xi[3] - kv[1] * s_v[1],
            k.inertia * xid[2] + spring - kv[2] * s_v[2],
            -ml * s * xid[0] + ml * c * xid[1] + k.ml2 * xid[3] - spring,
        ];
        (big_q, s_v)
    }
}

impl Controller for Passivity {
    type State = SVector<f64, 8>;
    /// (q_d, qd_d, qdd_d) from (4.2).
    type Ref = [Vector4<f64>; 3];
    const WIDE_LANES: bool = true;
    const WIDE_LANES_AVX2_SAMPLED: bool = true;
    const REF_PIECES: bool = true;

    fn params(&self) -> &Params {
        &self.params
    }

    fn initial(&self, x0: &[f64; 8]) -> Self::State {
        SVector::<f64, 8>::from_column_slice(x0)
    }

    #[inline(always)]
    fn reference(&self, t: f64) -> Self::Ref {
        let (t0, t1) = self.traj.bounds();
        if t < t0 {
            self.held[0]
        } else if t >= t1 {
            self.held[1]
        } else {
            desired_q(&self.params, &self.traj.eval(t))
        }
    }

    #[inline(always)]
    fn reference_block(&self, ts: &[f64], out: &mut [Self::Ref]) {
        let k = ThetaConsts::new(&self.params);
        let n = ts.len().min(out.len());
        let mut i = 0;
        while i + LANES <= n {
            let tt = [ts[i], ts[i + 1], ts[i + 2], ts[i + 3]];
            let moving = flat4(&self.traj, &k, &tt);
            for j in 0..LANES {
                out[i + j] = match (held_of(&self.traj, &self.held, tt[j]), &moving) {
                    (Some(h), _) => h,
                    (None, Some((f, th))) => desired_q_th(&f[j], &th[j]),
                    (None, None) => self.reference(tt[j]),
                };
            }
            i += LANES;
        }
        for j in i..n {
            out[j] = self.reference(ts[j]);
        }
    }

    #[inline(always)]
    fn reference_piece(
        &self,
        ts: &[f64; LANES],
        out: &mut [Self::Ref],
        work: &mut RefPieces,
        piece: usize,
    ) {
        let block = |ts: &[f64; LANES], out: &mut [Self::Ref]| self.reference_block(ts, out);
        let of = desired_q_th;
        reference_piece4(&self.traj, &self.params, ts, out, work, piece, block, of);
    }

    #[inline]
    fn reference_may_move(&self, ts: &[f64]) -> bool {
        self.traj.may_move_within(ts)
    }

    #[inline]
    fn q_ref(r: &Self::Ref) -> Vector4<f64> {
        r[0]
    }

    #[inline(always)]
    fn q_ref_block(&self, ts: &[f64], out: &mut [Vector4<f64>]) {
        let one = |t: f64| self.reference(t)[0];
        desired_q_block(&self.traj, &self.params, ts, out, one);
    }

    fn gains(&self) -> [f64; GAIN_LEN] {
        self.gains
    }

    fn gain_len(&self) -> usize {
        7
    }

    fn check_gains(&self, g: &[f64; GAIN_LEN]) -> Result<()> {
        check_pbc(&g[..4], &g[4..7]).map_err(as_gains)
    }

    #[inline(always)]
    fn law_with<T: Real>(
        &self,
        g: &[T; GAIN_LEN],
        r: &Self::Ref,
        z: &[T; 12],
        s: T,
        c: T,
    ) -> ([T; 3], [T; 4]) {
        let q = [z[0], z[1], z[2], z[3]];
        let qd = [z[4], z[5], z[6], z[7]];
        let (big_q, _) = self.full_law_g(g, r, &q, &qd, s, c);
        ([big_q[0], big_q[1], big_q[2]], [T::splat(0.0); 4])
    }
}

/// Flatness-based dynamic feedback linearization (Proposition 4.1, corrected).
#[derive(Clone, Debug)]
pub struct Flatness {
    params: Params,
    consts: Consts<f64>,
    traj: Trajectory,
    /// The reference while the plan rests before / after its motion.
    held: [FlatRef; 2],
    /// `beta` row-major: `beta[i] = (b0, b1, b2, b3)` for flat output i.
    gains: [f64; GAIN_LEN],
    ext0: [f64; 4],
}

/// True when s^4 + b3 s^3 + b2 s^2 + b1 s + b0 is Hurwitz (Routh-Hurwitz for degree 4).
pub fn is_hurwitz(b: &[f64; 4]) -> bool {
    let [b0, b1, b2, b3] = *b;
    b.iter().all(|v| v.is_finite() && *v > 0.0)
        && b3 * b2 > b1
        && b3 * b2 * b1 > b1 * b1 + b3 * b3 * b0
}

impl Flatness {
    /// Validated construction: each row of `beta` Hurwitz; `ext0` finite.
    pub fn new(
        params: Params,
        traj: Trajectory,
        beta: [[f64; 4]; 3],
        ext0: [f64; 4],
    ) -> Result<Self> {
        check_beta(&beta)?;
        if !ext0.iter().all(|v| v.is_finite()) {
            return Err(Error::invalid("extension0", "must be finite"));
        }
        let held = [
            FlatRef::new(&params, traj.held(true)),
            FlatRef::new(&params, traj.held(false)),
        ];
        Ok(Flatness {
            params,
            consts: Consts::new(&params),
            traj,
            held,
            gains: std::array::from_fn(|j| beta[j / 4][j % 4]),
            ext0,
        })
    }
}

/// The plan's flat derivatives 0..=4 and the desired q at one time.
#[derive(Clone, Copy, Debug)]
pub struct FlatRef {
    star: Flat,
    q_ref: Vector4<f64>,
}

impl FlatRef {
    #[inline(always)]
    fn new(p: &Params, star: Flat) -> Self {
        FlatRef {
            star,
            q_ref: desired_q(p, &star)[0],
        }
    }
}

impl Controller for Flatness {
    type State = SVector<f64, 12>;
    type Ref = FlatRef;
    const WIDE_LANES: bool = true;
    const WIDE_LANES_AVX2: bool = true;
    const REF_AHEAD_FOUR: bool = false;
    const REF_PIECES: bool = true;
    const SINCOS_AHEAD: bool = true;

    fn params(&self) -> &Params {
        &self.params
    }

    #[inline(always)]
    fn model_consts(&self) -> Option<&Consts<f64>> {
        Some(&self.consts)
    }

    fn initial(&self, x0: &[f64; 8]) -> Self::State {
        let mut z = SVector::<f64, 12>::zeros();
        z.fixed_rows_mut::<8>(0).copy_from_slice(x0);
        z.fixed_rows_mut::<4>(8).copy_from_slice(&self.ext0);
        z
    }

    #[inline(always)]
    fn reference(&self, t: f64) -> FlatRef {
        let (t0, t1) = self.traj.bounds();
        if t < t0 {
            self.held[0]
        } else if t >= t1 {
            self.held[1]
        } else {
            FlatRef::new(&self.params, self.traj.eval(t))
        }
    }

    #[inline(always)]
    fn reference_block(&self, ts: &[f64], out: &mut [FlatRef]) {
        let k = ThetaConsts::new(&self.params);
        let n = ts.len().min(out.len());
        let mut i = 0;
        while i + LANES <= n {
            let tt = [ts[i], ts[i + 1], ts[i + 2], ts[i + 3]];
            let moving = flat4(&self.traj, &k, &tt);
            for j in 0..LANES {
                out[i + j] = match (held_of(&self.traj, &self.held, tt[j]), &moving) {
                    (Some(h), _) => h,
                    (None, Some((f, th))) => FlatRef {
                        star: f[j],
                        q_ref: desired_q_th(&f[j], &th[j])[0],
                    },
                    (None, None) => self.reference(tt[j]),
                };
            }
            i += LANES;
        }
        for j in i..n {
            out[j] = self.reference(ts[j]);
        }
    }

    #[inline(always)]
    fn reference_piece(
        &self,
        ts: &[f64; LANES],
        out: &mut [FlatRef],
        work: &mut RefPieces,
        piece: usize,
    ) {
        let block = |ts: &[f64; LANES], out: &mut [FlatRef]| self.reference_block(ts, out);
        let of = |f: &Flat, th: &[f64; 3]| FlatRef {
            star: *f,
            q_ref: desired_q_th(f, th)[0],
        };
        reference_piece4(&self.traj, &self.params, ts, out, work, piece, block, of);
    }

    #[inline]
    fn reference_may_move(&self, ts: &[f64]) -> bool {
        self.traj.may_move_within(ts)
    }

    #[inline]
    fn q_ref(r: &FlatRef) -> Vector4<f64> {
        r.q_ref
    }

    #[inline(always)]
    fn q_ref_block(&self, ts: &[f64], out: &mut [Vector4<f64>]) {
        let one = |t: f64| self.reference(t).q_ref;
        desired_q_block(&self.traj, &self.params, ts, out, one);
    }

    fn gains(&self) -> [f64; GAIN_LEN] {
        self.gains
    }

    fn gain_len(&self) -> usize {
        GAIN_LEN
    }

    fn check_gains(&self, g: &[f64; GAIN_LEN]) -> Result<()> {
        check_beta(&beta_of(g)).map_err(as_gains)
    }

    #[inline(always)]
    fn law_with<T: Real>(
        &self,
        g: &[T; GAIN_LEN],
        r: &FlatRef,
        z: &[T; 12],
        s: T,
        c: T,
    ) -> ([T; 3], [T; 4]) {
        let k = Consts::<T>::splat(&self.consts);
        let q = [z[0], z[1], z[2], z[3]];
        let qd = [z[4], z[5], z[6], z[7]];
        let ext = [z[8], z[9], z[10], z[11]];
        let star = &r.star;
        let y = flat_from_state_g(&k, &q, &qd, &ext, s, c);
        // v = y*'''' - sum_k beta_k e^(k): the error obeys p(d/dt) e = 0.
        let mut v = [T::splat(0.0); 3];
        for (i, vi) in v.iter_mut().enumerate() {
            let b = [g[4 * i], g[4 * i + 1], g[4 * i + 2], g[4 * i + 3]];
            let st = |k: usize| T::splat(star[k][i]);
            *vi = st(4)
                - b[0] * (y[0][i] - st(0))
                - b[1] * (y[1][i] - st(1))
                - b[2] * (y[2][i] - st(2))
                - b[3] * (y[3][i] - st(3));
        }
        let inv = extension_inverse_g(&k, &[y[0], y[1], y[2], y[3], v], s, c);
        ([ext[0], ext[2], inv[2]], [ext[1], inv[0], ext[3], inv[1]])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn within_checks_every_entry_and_fails_for_nan_and_infinities() {
        let z = [0.5, -2.0, 1.0, 0.0];
        assert!(within(&z, 2.0));
        assert!(!within(&z, 1.999));
        // Any one entry out of bounds fails, wherever it is (no entry is skipped).
        for i in 0..z.len() {
            let mut w = z;
            w[i] = 3.0;
            assert!(!within(&w, 2.0), "entry {i}");
            w[i] = f64::NAN;
            assert!(!within(&w, f64::INFINITY), "NaN at {i}");
            w[i] = f64::NEG_INFINITY;
            assert!(!within(&w, f64::INFINITY), "infinity at {i}");
        }
        assert!(within(&[f64::MAX, -f64::MAX], f64::INFINITY));
        assert!(within(&[], 0.0));
        let s = SVector::<f64, 12>::from_element(1.5);
        assert!(s.within(1.5) && !s.within(1.0));
    }

    #[test]
    fn lanes_within_is_within_lane_by_lane() {
        // Four states of three coordinates in lanes; each lane's flag is `within` of its own
        // entries, whichever coordinate or lane is out of bounds, NaN or infinite.
        let states = [
            [0.5, -2.0, 1.0],
            [0.0, 1.5, -1.5],
            [2.0, 2.0, -2.0],
            [1.0, 0.0, 0.25],
        ];
        let lanes = |st: &[[f64; 3]; 4]| -> [F4; 3] { array_of(|c| F4(array_of(|i| st[i][c]))) };
        let check = |st: &[[f64; 3]; 4], bound: f64| {
            let got = lanes_within(&lanes(st), bound);
            for (i, s) in st.iter().enumerate() {
                assert_eq!(
                    got[i],
                    within(s, bound),
                    "lane {i} of {st:?}, bound {bound}"
                );
            }
            got
        };
        assert_eq!(check(&states, 2.0), [true; 4]);
        assert_eq!(check(&states, 1.75), [false, true, false, true]);
        for i in 0..4 {
            for c in 0..3 {
                for bad in [3.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                    let mut st = states;
                    st[i][c] = bad;
                    let bound = if bad == 3.0 { 2.0 } else { f64::INFINITY };
                    let got = check(&st, bound);
                    assert!(!got[i], "lane {i} coordinate {c} = {bad}");
                }
            }
        }
        assert_eq!(lanes_within::<F4, 4>(&[], 0.0), [true; 4]);
    }

    #[test]
    fn routh_hurwitz_agrees_with_known_polynomials() {
        // (s+2)^4 = s^4 + 8 s^3 + 24 s^2 + 32 s + 16
        assert!(is_hurwitz(&[16.0, 32.0, 24.0, 8.0]));
        // (s-1)(s+2)^3 has a right-half-plane root.
        // (s-1)(s^3+6s^2+12s+8) = s^4 + 5 s^3 + 6 s^2 - 4 s - 8
        assert!(!is_hurwitz(&[-8.0, -4.0, 6.0, 5.0]));
        // s^4 + s^3 + s^2 + s + 1: all coefficients positive but roots on the unit circle (5th roots of unity).
        assert!(!is_hurwitz(&[1.0, 1.0, 1.0, 1.0]));
    }

    #[test]
    fn pbc_is_zero_effort_at_rest_on_plan() {
        let p = Params::default();
        let tr = Trajectory::constant([0.5, 0.5, 0.7]);
        let c = Passivity::new(p, tr, [1.0; 4], [10.0, 10.0, 2.0]).unwrap();
        let z = c.initial(&[0.5, 0.5, 0.7, 0.7, 0.0, 0.0, 0.0, 0.0]);
        let ev = c.eval(3.0, &z);
        assert!(ev.u.amax() < 1e-15);
    }

    /// Every number of a reference, as bits.
    fn bits_pbc(r: &[Vector4<f64>; 3]) -> Vec<u64> {
        r.iter()
            .flat_map(|v| v.iter().map(|x| x.to_bits()))
            .collect()
    }

    fn bits_flat(r: &FlatRef) -> Vec<u64> {
        let star = r
            .star
            .iter()
            .flat_map(|row| row.iter().map(|x| x.to_bits()));
        star.chain(r.q_ref.iter().map(|x| x.to_bits())).collect()
    }

    /// Times across a two-leg plan on [10, 30] s (breaks 10, 18, 30): held before and after,
    /// both edges exactly, the inner break, just around them, and a dense run in motion, in
    /// blocks of every length so that lanes mix held and moving times and segments.
    fn block_times() -> Vec<f64> {
        let mut ts = vec![
            0.0,
            9.999,
            10.0,
            10.0 + 1e-12,
            18.0 - 1e-12,
            18.0,
            29.9995,
            30.0,
        ];
        ts.extend([30.0 - 1e-13, 30.0005, 45.0, 10.0, 30.0]);
        let h = 1e-3;
        for k in 9_990..10_030_u64 {
            ts.push(k as f64 * h);
            ts.push(k as f64 * h + 0.5 * h);
        }
        for k in (10_000..30_010_u64).step_by(37) {
            ts.push(k as f64 * h + 0.5 * h);
            ts.push((k + 1) as f64 * h);
        }
        ts
    }

    fn two_leg_plan() -> Trajectory {
        let pts = [[0.5, 0.5, 0.7], [1.1, 0.8, 0.2], [1.5, 1.5, 0.7]];
        crate::trajectory::rest_to_rest_tour(&pts, &[10.0, 18.0, 30.0]).unwrap()
    }

    /// The PBC and the flatness law on [`two_leg_plan`].
    fn two_laws() -> (Passivity, Flatness) {
        let p = Params::new(2.0, 0.8, 0.6, 0.35, 3.0).unwrap();
        let pbc = Passivity::new(p, two_leg_plan(), [1.0; 4], [10.0, 10.0, 2.0]).unwrap();
        let flat = Flatness::new(p, two_leg_plan(), [[16.0, 32.0, 24.0, 8.0]; 3], [0.0; 4]);
        (pbc, flat.unwrap())
    }

    /// `f` on windows of [`block_times`] from every start 0..5 and of several lengths (over
    /// rest, both legs and the segment boundary); how many of their times are in motion.
    fn over_windows(mut f: impl FnMut(&[f64])) -> usize {
        let ts = block_times();
        let mut moving = 0;
        for start in 0..5 {
            for len in [1, 3, 4, 5, 8, 13, ts.len() - start] {
                let w = &ts[start..(start + len).min(ts.len())];
                f(w);
                moving += w.iter().filter(|t| (10.0..30.0).contains(*t)).count();
            }
        }
        moving
    }

    #[test]
    fn block_references_equal_per_time_references_bitwise() {
        let (pbc, flat) = two_laws();
        let moving = over_windows(|ts| {
            let mut a = vec![pbc.held[0]; ts.len()];
            pbc.reference_block(ts, &mut a);
            let mut b = vec![flat.held[0]; ts.len()];
            flat.reference_block(ts, &mut b);
            for (i, &t) in ts.iter().enumerate() {
                assert_eq!(bits_pbc(&a[i]), bits_pbc(&pbc.reference(t)), "pbc t={t}");
                let want = bits_flat(&flat.reference(t));
                assert_eq!(bits_flat(&b[i]), want, "flat t={t}");
            }
        });
        assert!(moving > 1000, "{moving} times in motion");
        // Held times give the held references themselves.
        let mut a = [pbc.held[1]; 2];
        pbc.reference_block(&[0.0, 31.0], &mut a);
        assert_eq!(bits_pbc(&a[0]), bits_pbc(&pbc.held[0]));
        assert_eq!(bits_pbc(&a[1]), bits_pbc(&pbc.held[1]));
    }

    #[test]
    fn block_desired_q_equals_the_whole_references_q_bitwise() {
        // Both laws: four times at once in one segment in motion, one by one elsewhere.
        let (pbc, flat) = two_laws();
        let bits = |q: &Vector4<f64>| q.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        let moving = over_windows(|ts| {
            let mut a = vec![Vector4::repeat(f64::NAN); ts.len()];
            pbc.q_ref_block(ts, &mut a);
            let mut b = vec![Vector4::repeat(f64::NAN); ts.len()];
            flat.q_ref_block(ts, &mut b);
            for (i, &t) in ts.iter().enumerate() {
                let want = Passivity::q_ref(&pbc.reference(t));
                assert_eq!(bits(&a[i]), bits(&want), "pbc t={t}");
                let want = Flatness::q_ref(&flat.reference(t));
                assert_eq!(bits(&b[i]), bits(&want), "flat t={t}");
            }
        });
        assert!(moving > 1000, "{moving} times in motion");
    }

    /// `c`'s references in pieces at every four consecutive times of [`block_times`] (from
    /// each of four offsets) against its block, bitwise; how many went in pieces.
    fn pieces_against_block<C: Controller>(
        c: &C,
        held: C::Ref,
        bits: impl Fn(&C::Ref) -> Vec<u64>,
    ) -> usize {
        let ts = block_times();
        let (mut split, mut whole) = (0, 0);
        let mut work = RefPieces::default();
        for start in 0..4 {
            for tt in ts[start..].chunks_exact(LANES) {
                let tt: &[f64; LANES] = tt.try_into().unwrap();
                // Stale buffers and work from the times before must not leak into the result.
                let mut a = [held; LANES];
                for piece in 0..REF_PIECE_COUNT {
                    c.reference_piece(tt, &mut a, &mut work, piece);
                }
                let mut b = [held; LANES];
                c.reference_block(tt, &mut b);
                for ((x, y), t) in a.iter().zip(&b).zip(tt) {
                    assert_eq!(bits(x), bits(y), "t={t}");
                }
                if work.plan.is_some() {
                    split += 1;
                } else {
                    whole += 1;
                }
            }
        }
        // Both ways were taken: in motion in one segment, and held or across segments.
        assert!(whole > 5, "{split} in pieces, {whole} at once");
        split
    }

    #[test]
    fn references_in_pieces_equal_the_block_bitwise() {
        let p = Params::new(2.0, 0.8, 0.6, 0.35, 3.0).unwrap();
        let pbc = Passivity::new(p, two_leg_plan(), [1.0; 4], [10.0, 10.0, 2.0]).unwrap();
        assert!(pieces_against_block(&pbc, pbc.held[1], bits_pbc) > 500);
        let flat = Flatness::new(p, two_leg_plan(), [[16.0, 32.0, 24.0, 8.0]; 3], [0.0; 4]);
        let flat = flat.unwrap();
        assert!(pieces_against_block(&flat, flat.held[1], bits_flat) > 500);
    }

    #[test]
    fn references_may_move_only_where_a_time_is_in_motion() {
        let p = Params::default();
        let pbc = Passivity::new(p, two_leg_plan(), [1.0; 4], [10.0, 10.0, 2.0]).unwrap();
        assert!(!pbc.reference_may_move(&[0.0, 5.0, 9.9995]));
        assert!(!pbc.reference_may_move(&[30.0, 31.0]));
        assert!(!pbc.reference_may_move(&[]));
        assert!(pbc.reference_may_move(&[9.9995, 10.0]));
        assert!(pbc.reference_may_move(&[29.0, 29.9995, 30.0]));
        assert!(pbc.reference_may_move(&[9.0, 31.0]));
    }

    #[test]
    fn rejects_bad_gains() {
        let p = Params::default();
        let tr = Trajectory::constant([0.0; 3]);
        assert_eq!(
            Passivity::new(p, tr.clone(), [1.0, 0.0, 1.0, 1.0], [1.0; 3])
                .unwrap_err()
                .field(),
            "lam"
        );
        assert_eq!(
            Passivity::new(p, tr.clone(), [1.0; 4], [1.0, -1.0, 1.0])
                .unwrap_err()
                .field(),
            "kv"
        );
        assert_eq!(
            Flatness::new(p, tr, [[1.0; 4]; 3], [0.0; 4])
                .unwrap_err()
                .field(),
            "beta"
        );
    }
}
