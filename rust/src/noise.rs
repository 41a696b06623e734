//! Counter-based sensor noise: Philox4x64-10 keyed by `(seed, sample)` with the counter
//! `(block, period, stream, 0)`, and Box–Muller normals from its output.
//!
//! A sample's noise at control period `k` is a pure function of `(seed, sample, k, channel)`:
//! it does not depend on threads, chunking, executors or the order in which samples run. The
//! generator is the one NumPy ships as `numpy.random.Philox` (Random123's Philox4x64 with 10
//! rounds), so the pure-Python reference draws the same bits from NumPy itself: with
//! `Philox(key=[seed, sample], counter=[0, k, stream, 0])`, `random_raw(8)` yields the blocks for
//! counters `(1, k, stream, 0)` and `(2, k, stream, 0)` (NumPy increments before it generates).

/// Philox multipliers and Weyl key increments (Random123).
const M0: u64 = 0xD2E7_470E_E14C_6C93;
const M1: u64 = 0xCA5A_8263_9512_1157;
const W0: u64 = 0x9E37_79B9_7F4A_7C15;
const W1: u64 = 0xBB67_AE85_84CA_A73B;

/// Stream word of the counter for sensor noise (ASCII "SENS").
pub const SENSOR_STREAM: u64 = 0x5345_4E53;

/// Normals per measurement: four position channels then four rate channels.
pub const CHANNELS: usize = 8;

#[inline(always)]
fn mulhilo(a: u64, b: u64) -> (u64, u64) {
    let p = u128::from(a) * u128::from(b);
    ((p >> 64) as u64, p as u64)
}

/// One Philox round on `c` with the round key `k`.
#[inline(always)]
fn round(c: [u64; 4], k: [u64; 2]) -> [u64; 4] {
    let (hi0, lo0) = mulhilo(M0, c[0]);
    let (hi1, lo1) = mulhilo(M1, c[2]);
    [hi1 ^ c[1] ^ k[0], lo1, hi0 ^ c[3] ^ k[1], lo0]
}

/// The key of round `i + 1` from that of round `i` (the Weyl sequence).
#[inline(always)]
fn bump(k: [u64; 2]) -> [u64; 2] {
    [k[0].wrapping_add(W0), k[1].wrapping_add(W1)]
}

/// One Philox4x64-10 block: four 64-bit outputs for `counter` under `key`.
#[inline(always)]
pub fn philox4x64_10(counter: [u64; 4], key: [u64; 2]) -> [u64; 4] {
    let mut c = round(counter, key);
    let mut k = key;
    for _ in 1..10 {
        k = bump(k);
        c = round(c, k);
    }
    c
}

/// Two Philox4x64-10 blocks under one key, round by round side by side: the two chains of
/// multiplications are independent, so the core overlaps them (the same bits as two calls of
/// [`philox4x64_10`]).
#[inline(always)]
fn philox_two(a: [u64; 4], b: [u64; 4], key: [u64; 2]) -> ([u64; 4], [u64; 4]) {
    let (mut a, mut b) = (round(a, key), round(b, key));
    let mut k = key;
    for _ in 1..10 {
        k = bump(k);
        a = round(a, k);
        b = round(b, k);
    }
    (a, b)
}

/// [`mulhilo`] of `m` with every lane of `a`, in 32-bit halves: the four partial products are
/// 32 x 32 -> 64-bit multiplications, which SIMD builds run on all lanes at once (a
/// 64 x 64 -> 128-bit one has no vector instruction). The same 128-bit product exactly.
#[inline(always)]
fn mulhilo_lanes<const N: usize>(m: u64, a: &[u64; N]) -> ([u64; N], [u64; N]) {
    const LOW: u64 = 0xFFFF_FFFF;
    let (m0, m1) = (m & LOW, m >> 32);
    let mut hi = [0; N];
    let mut lo = [0; N];
    for i in 0..N {
        let (a0, a1) = (a[i] & LOW, a[i] >> 32);
        let (p00, p01, p10, p11) = (a0 * m0, a0 * m1, a1 * m0, a1 * m1);
        // Below 3 * 2^32: the carry into the high word and the low word's upper half.
        let mid = (p00 >> 32) + (p01 & LOW) + (p10 & LOW);
        hi[i] = p11 + (p01 >> 32) + (p10 >> 32) + (mid >> 32);
        lo[i] = (mid << 32) | (p00 & LOW);
    }
    (hi, lo)
}

/// [`philox4x64_10`] of `N` lanes at once, coordinate-major (`counter[j][i]` is word `j` of
/// lane `i`'s counter): the same words, lane by lane.
#[inline(always)]
fn philox_lanes<const N: usize>(counter: [[u64; N]; 4], key: [[u64; N]; 2]) -> [[u64; N]; 4] {
    let mut k = key;
    let mut c = round_lanes(&counter, &k);
    for _ in 1..10 {
        for v in &mut k[0] {
            *v = v.wrapping_add(W0);
        }
        for v in &mut k[1] {
            *v = v.wrapping_add(W1);
        }
        c = round_lanes(&c, &k);
    }
    c
}

/// [`round`] of `N` lanes at once.
#[inline(always)]
fn round_lanes<const N: usize>(c: &[[u64; N]; 4], k: &[[u64; N]; 2]) -> [[u64; N]; 4] {
    let (hi0, lo0) = mulhilo_lanes(M0, &c[0]);
    let (hi1, lo1) = mulhilo_lanes(M1, &c[2]);
    let mut x0 = [0; N];
    let mut x2 = [0; N];
    for i in 0..N {
        x0[i] = hi1[i] ^ c[1][i] ^ k[0][i];
        x2[i] = hi0[i] ^ c[3][i] ^ k[1][i];
    }
    [x0, lo1, x2, lo0]
}

/// The eight raw 64-bit words behind the normals of `(seed, sample, period)`.
#[inline]
pub fn raw_words(seed: u64, sample: u64, period: u64) -> [u64; CHANNELS] {
    words_of(seed, sample, period, ALL_PAIRS)
}

/// Box–Muller on one pair of words (see [`normals`]).
#[inline(always)]
fn box_muller(w0: u64, w1: u64) -> (f64, f64) {
    let (u1, u2) = uniforms(w0, w1);
    normal_pair(u1, u2)
}

/// Box–Muller's pair of normals `(r cos a, r sin a)` of its two uniforms ([`uniforms`]):
/// `r = sqrt(-2 ln u1)`, `a = 2 pi u2`.
#[inline(always)]
pub fn normal_pair(u1: f64, u2: f64) -> (f64, f64) {
    let (r, a) = polar_of(u1, u2);
    from_polar(r, a)
}

/// The pair of normals `(r cos a, r sin a)` of Box–Muller's radius `r` and angle `a`.
#[inline(always)]
fn from_polar(r: f64, a: f64) -> (f64, f64) {
    (r * a.cos(), r * a.sin())
}

/// Box–Muller's two uniforms of one pair of words (see [`normals`]): `u1 = ((w0 >> 11) + 1)
/// 2^-53` in (0, 1] and `u2 = (w1 >> 11) 2^-53` in [0, 1).
#[inline(always)]
pub fn uniforms(w0: u64, w1: u64) -> (f64, f64) {
    // 2^-53.
    const SCALE: f64 = 1.0 / 9_007_199_254_740_992.0;
    // Both integers are below 2^53 + 1 and so fit an i64 exactly: the signed conversion (one
    // instruction) gives the same double as the unsigned one.
    let u1 = (((w0 >> 11) + 1) as i64) as f64 * SCALE;
    let u2 = ((w1 >> 11) as i64) as f64 * SCALE;
    (u1, u2)
}

/// The radius `r = sqrt(-2 ln u1)` and the angle `2 pi u2` of Box–Muller's uniforms.
#[inline(always)]
fn polar_of(u1: f64, u2: f64) -> (f64, f64) {
    // `ln` is a pure intrinsic that the optimiser may hoist out of a caller's `if`: the opaque
    // copy keeps a pair that is not drawn from costing its logarithm anyway.
    let r = (-2.0 * std::hint::black_box(u1).ln()).sqrt();
    (r, std::f64::consts::TAU * u2)
}

/// Streams of [`philox_lanes`] at once: one vector of words per coordinate.
pub const MAX_LANES: usize = 8;

/// Largest number of streams [`normals_sorted_into`] draws for at once.
pub const MAX_STREAMS: usize = 64;

/// Pairs of normals per stream.
const PAIRS: usize = CHANNELS / 2;

/// Pairs of normals [`normals_sorted_into`] draws for at once, at most.
const MAX_PAIRS: usize = MAX_STREAMS * PAIRS;

/// Buckets of angle that [`normals_sorted_into`] orders its pairs by.
const BUCKETS: usize = 64;

/// The working memory of [`normals_sorted_into`], kept from call to call by its caller (no
/// value carries over from one call to the next).
#[derive(Clone, Debug)]
pub struct SortScratch {
    /// `(slot, u1, u2)` of each pair in stream order, `slot = CHANNELS stream + 2 pair`.
    items: [(u16, f64, f64); MAX_PAIRS],
    /// The bucket of each pair's angle.
    bucket: [u8; MAX_PAIRS],
    /// The pairs in ascending order of bucket.
    order: [u16; MAX_PAIRS],
}

impl Default for SortScratch {
    fn default() -> Self {
        SortScratch {
            items: [(0, 0.0, 0.0); MAX_PAIRS],
            bucket: [0; MAX_PAIRS],
            order: [0; MAX_PAIRS],
        }
    }
}

/// [`normals_of`] of up to [`MAX_STREAMS`] streams at once (the samples of a batch at its
/// coming periods, or one sample's coming periods): for each stream `i` with `draw[i]`, the
/// channels of the pairs set in `pairs` of `out[i]` become those of `normals_of(seeds[i],
/// samples[i], periods[i], pairs)` bitwise; every other value of `out` is left as it was (so
/// a buffer that starts zeroed holds `normals_of`'s zeros there).
///
/// The two Philox blocks of [`MAX_LANES`] streams are generated at once, and the cosines and
/// sines of all the angles are taken in ascending order of angle (sorted into 64 buckets): the
/// platform's `sincos` branches on its argument's range, and angles in order keep those
/// branches predicted, the better the longer the runs of one range are: the calls alone take
/// 0.80x their time in stream order when sorted into eight buckets by blocks of 32 pairs, and
/// 0.72x in 64 buckets by blocks of 256 (`noise_floor order`, `benches/noise_floor.rs`). The
/// values do not depend on the order of the calls.
///
/// # Panics
/// When the slices' lengths differ, `out` is shorter, or there are more than [`MAX_STREAMS`]
/// streams.
#[inline(always)]
pub fn normals_sorted_into(
    seeds: &[u64],
    samples: &[u64],
    periods: &[u64],
    draw: &[bool],
    pairs: u8,
    out: &mut [[f64; CHANNELS]],
    scratch: &mut SortScratch,
) {
    let n = seeds.len();
    assert!(n <= MAX_STREAMS, "at most {MAX_STREAMS} streams at once");
    assert!(
        samples.len() == n && periods.len() == n && draw.len() == n && out.len() >= n,
        "one sample, period, draw and output per seed"
    );
    let mut start = [0usize; BUCKETS + 1];
    let mut m = 0;
    for c in (0..n).step_by(MAX_LANES) {
        let len = (n - c).min(MAX_LANES);
        // Lanes past the last stream repeat it (their words are not used).
        let lanes =
            |v: &[u64]| -> [u64; MAX_LANES] { std::array::from_fn(|i| v[c + i.min(len - 1)]) };
        let key = [lanes(seeds), lanes(samples)];
        let at = lanes(periods);
        let counter = |block: u64| {
            [
                [block; MAX_LANES],
                at,
                [SENSOR_STREAM; MAX_LANES],
                [0; MAX_LANES],
            ]
        };
        let (first, second) = (philox_lanes(counter(1), key), philox_lanes(counter(2), key));
        for i in (0..len).filter(|&i| draw[c + i]) {
            let w = [
                first[0][i],
                first[1][i],
                first[2][i],
                first[3][i],
                second[0][i],
                second[1][i],
                second[2][i],
                second[3][i],
            ];
            for p in (0..PAIRS).filter(|&p| pairs & (1 << p) != 0) {
                let (u1, u2) = uniforms(w[2 * p], w[2 * p + 1]);
                // u2 < 1, so the bucket is below BUCKETS.
                let b = (u2 * BUCKETS as f64) as usize;
                scratch.items[m] = (((c + i) * CHANNELS + 2 * p) as u16, u1, u2);
                scratch.bucket[m] = b as u8;
                start[b + 1] += 1;
                m += 1;
            }
        }
    }
    for b in 1..=BUCKETS {
        start[b] += start[b - 1];
    }
    for k in 0..m {
        let b = scratch.bucket[k] as usize;
        scratch.order[start[b]] = k as u16;
        start[b] += 1;
    }
    let flat = out.as_flattened_mut();
    for &k in &scratch.order[..m] {
        let (slot, u1, u2) = scratch.items[k as usize];
        // The place checked before the values are computed: no branch between the cosine and
        // the sine, which the compiler then takes in one `sincos` call.
        let dst = &mut flat[slot as usize..slot as usize + 2];
        let (z0, z1) = normal_pair(u1, u2);
        dst[0] = z0;
        dst[1] = z1;
    }
}

/// Eight independent standard normals for `(seed, sample, period)`, channel `j` at index `j`.
///
/// Pairs of words `(w[2i], w[2i+1])` become `u1 = ((w >> 11) + 1) 2^-53` in (0, 1] and
/// `u2 = (w >> 11) 2^-53` in [0, 1), then `r = sqrt(-2 ln u1)`, `z[2i] = r cos(2 pi u2)`,
/// `z[2i+1] = r sin(2 pi u2)` (Box–Muller), in exactly this order of IEEE operations.
#[inline]
pub fn normals(seed: u64, sample: u64, period: u64) -> [f64; CHANNELS] {
    normals_of(seed, sample, period, ALL_PAIRS)
}

/// Every pair of channels (see [`normals_of`]).
pub const ALL_PAIRS: u8 = 0b1111;

/// The pairs of channels `(2i, 2i+1)` that [`normals_of`] must compute for standard deviations
/// `sigma` (channel order of [`normals`]): bit `i` is set when either channel's is non-zero.
pub fn pairs_needed(sigma: &[f64; CHANNELS]) -> u8 {
    (0..CHANNELS / 2)
        .filter(|&i| sigma[2 * i] != 0.0 || sigma[2 * i + 1] != 0.0)
        .fold(0, |m, i| m | 1 << i)
}

/// The raw words of [`raw_words`] that the pairs of channels set in `pairs` use (bit `i`:
/// words `2i` and `2i + 1`), the others 0: the second Philox block is generated only when pair
/// 2 or 3 is asked for, the first only for pair 0 or 1.
#[inline(always)]
pub fn words_of(seed: u64, sample: u64, period: u64, pairs: u8) -> [u64; CHANNELS] {
    let key = [seed, sample];
    let ca = [1, period, SENSOR_STREAM, 0];
    let cb = [2, period, SENSOR_STREAM, 0];
    if pairs & 0b1100 == 0 {
        let a = philox4x64_10(ca, key);
        [a[0], a[1], a[2], a[3], 0, 0, 0, 0]
    } else if pairs & 0b0011 == 0 {
        let b = philox4x64_10(cb, key);
        [0, 0, 0, 0, b[0], b[1], b[2], b[3]]
    } else {
        let (a, b) = philox_two(ca, cb, key);
        [a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3]]
    }
}

/// The normals of pair `i` (channels `2i` and `2i + 1`) into `z`, from the words `w` of
/// [`raw_words`] (or [`words_of`] with pair `i` asked for).
#[inline(always)]
pub fn draw_pair(w: &[u64; CHANNELS], i: usize, z: &mut [f64; CHANNELS]) {
    (z[2 * i], z[2 * i + 1]) = box_muller(w[2 * i], w[2 * i + 1]);
}

/// [`normals`] for the pairs of channels whose bit is set in `pairs` (bit `i`: channels `2i`
/// and `2i + 1`), bitwise the same values there; the other channels are 0.
#[inline(always)]
pub fn normals_of(seed: u64, sample: u64, period: u64, pairs: u8) -> [f64; CHANNELS] {
    let w = words_of(seed, sample, period, pairs);
    let mut z = [0.0; CHANNELS];
    for i in 0..CHANNELS / 2 {
        if pairs & (1 << i) != 0 {
            draw_pair(&w, i, &mut z);
        }
    }
    z
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn philox_matches_numpy() {
        // numpy.random.Philox(key=[1, 2], counter=[0, 0, 0, 0]).random_raw(8)
        assert_eq!(
            philox4x64_10([1, 0, 0, 0], [1, 2]),
            [
                5705853004827290377,
                6584680345644299050,
                680768428710196683,
                17743966978540583234
            ]
        );
        assert_eq!(
            philox4x64_10([2, 0, 0, 0], [1, 2]),
            [
                350372593450749763,
                7894911970127314984,
                6168362027868159645,
                13629296676170915562
            ]
        );
    }

    #[test]
    fn stream_matches_numpy_reference() {
        // ppr_rs.noise.raw_words(7, 3, 11) and .normals(7, 3, 11), drawn from numpy's Philox.
        assert_eq!(
            raw_words(7, 3, 11),
            [
                6354999249912745863,
                10912132693852136406,
                18235536196382885316,
                14000465537289069382,
                2135829374350364048,
                10958094365606657983,
                9043643797057571077,
                12192091048002754737
            ]
        );
        let bits: Vec<u64> = normals(7, 3, 11).iter().map(|z| z.to_bits()).collect();
        let want: Vec<u64> = [
            -1.2249636254678278,
            -0.7942016790131635,
            0.008545644193031965,
            -0.15151989510270533,
            -1.7244881241514067,
            -1.1568087134776215,
            -0.6338497606407233,
            -1.011872476475722,
        ]
        .iter()
        .map(|z: &f64| z.to_bits())
        .collect();
        assert_eq!(bits, want);
    }

    #[test]
    fn partial_pairs_are_the_full_stream_there() {
        for (seed, sample, period) in [(7, 3, 11), (0, 0, 0), (u64::MAX, 5, 1 << 40)] {
            let full = normals(seed, sample, period);
            assert_eq!(
                raw_words(seed, sample, period)[..4],
                philox4x64_10([1, period, SENSOR_STREAM, 0], [seed, sample])
            );
            assert_eq!(
                raw_words(seed, sample, period)[4..],
                philox4x64_10([2, period, SENSOR_STREAM, 0], [seed, sample])
            );
            for pairs in 0..=ALL_PAIRS {
                let part = normals_of(seed, sample, period, pairs);
                for j in 0..CHANNELS {
                    let want = if pairs & (1 << (j / 2)) != 0 {
                        full[j]
                    } else {
                        0.0
                    };
                    assert_eq!(
                        part[j].to_bits(),
                        want.to_bits(),
                        "pairs {pairs:04b} channel {j}"
                    );
                }
            }
        }
    }

    /// The generator as first written: one block at a time, a loop over the rounds with the
    /// key bumped inside it, unsigned conversions.
    fn normals_plain(seed: u64, sample: u64, period: u64) -> [f64; CHANNELS] {
        let block = |counter: [u64; 4]| {
            let (mut c, mut k) = (counter, [seed, sample]);
            for round in 0..10 {
                if round > 0 {
                    k = [k[0].wrapping_add(W0), k[1].wrapping_add(W1)];
                }
                let (hi0, lo0) = mulhilo(M0, c[0]);
                let (hi1, lo1) = mulhilo(M1, c[2]);
                c = [hi1 ^ c[1] ^ k[0], lo1, hi0 ^ c[3] ^ k[1], lo0];
            }
            c
        };
        let a = block([1, period, SENSOR_STREAM, 0]);
        let b = block([2, period, SENSOR_STREAM, 0]);
        let w = [a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3]];
        let mut z = [0.0; CHANNELS];
        for i in 0..CHANNELS / 2 {
            let u1 = ((w[2 * i] >> 11) + 1) as f64 * (1.0 / 9_007_199_254_740_992.0);
            let u2 = (w[2 * i + 1] >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0);
            let r = (-2.0 * u1.ln()).sqrt();
            let a = std::f64::consts::TAU * u2;
            z[2 * i] = r * a.cos();
            z[2 * i + 1] = r * a.sin();
        }
        z
    }

    #[test]
    fn the_fast_generator_is_bitwise_the_plain_one() {
        let bits = |z: [f64; CHANNELS]| z.map(f64::to_bits);
        for (seed, sample) in [(0, 0), (7, 3), (u64::MAX, u64::MAX), (1 << 63, 12345)] {
            for period in (0..20_000).chain([u64::MAX - 1, u64::MAX]) {
                let want = bits(normals_plain(seed, sample, period));
                assert_eq!(
                    bits(normals(seed, sample, period)),
                    want,
                    "{seed} {sample} {period}"
                );
            }
        }
        // The extremes of the uniform variates: u1 = 2^-53 and 1, u2 = 0 and 1 - 2^-53.
        for w in [0u64, u64::MAX, 1 << 11, (1 << 11) - 1] {
            let (z0, z1) = box_muller(w, w);
            let u1 = ((w >> 11) + 1) as f64 * (1.0 / 9_007_199_254_740_992.0);
            let u2 = (w >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0);
            let r = (-2.0 * u1.ln()).sqrt();
            let a = std::f64::consts::TAU * u2;
            assert_eq!(z0.to_bits(), (r * a.cos()).to_bits());
            assert_eq!(z1.to_bits(), (r * a.sin()).to_bits());
        }
    }

    #[test]
    fn pairs_follow_the_non_zero_deviations() {
        assert_eq!(pairs_needed(&[0.0; CHANNELS]), 0);
        assert_eq!(pairs_needed(&[1.0; CHANNELS]), ALL_PAIRS);
        assert_eq!(
            pairs_needed(&[0.0, 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0]),
            0b1001
        );
        assert_eq!(
            pairs_needed(&[0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0]),
            0b0110
        );
    }

    #[test]
    fn philox_of_several_lanes_is_each_lanes_bitwise() {
        // Inputs spread over the whole 64-bit range (a xorshift sequence), extremes included.
        let mut x = 0x1234_5678_9ABC_DEF0_u64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        for _ in 0..200 {
            let counter: [[u64; 8]; 4] = std::array::from_fn(|_| std::array::from_fn(|_| next()));
            let mut key: [[u64; 8]; 2] = std::array::from_fn(|_| std::array::from_fn(|_| next()));
            key[0][0] = u64::MAX;
            key[1][1] = 0;
            let got = philox_lanes(counter, key);
            for i in 0..8 {
                let want = philox4x64_10(counter.map(|c| c[i]), key.map(|k| k[i]));
                assert_eq!(got.map(|w| w[i]), want, "lane {i}");
            }
        }
        for a in [0, 1, u64::MAX, 1 << 32, (1 << 32) - 1, M0, M1] {
            for m in [M0, M1, u64::MAX, 1] {
                let (hi, lo) = mulhilo_lanes(m, &[a]);
                assert_eq!((hi[0], lo[0]), mulhilo(m, a), "{a:#x} {m:#x}");
            }
        }
    }

    /// [`normals_sorted_into`] of `N` streams into a zeroed array: `out[i]` is
    /// `normals_of(seeds[i], samples[i], periods[i], pairs)` where `draw[i]`, zeros elsewhere.
    fn normals_sorted<const N: usize>(
        seeds: &[u64; N],
        samples: &[u64; N],
        periods: &[u64; N],
        draw: &[bool; N],
        pairs: u8,
    ) -> [[f64; CHANNELS]; N] {
        let mut out = [[0.0; CHANNELS]; N];
        let mut scratch = SortScratch::default();
        normals_sorted_into(seeds, samples, periods, draw, pairs, &mut out, &mut scratch);
        out
    }

    #[test]
    fn normals_of_coming_periods_are_each_periods_bitwise() {
        // One sample's periods (the one-trajectory loop's block), every subset of pairs.
        let periods = [8, 9, 10, 11, 12, 13, 14, 15];
        let draw = [true, true, true, true, true, false, false, false];
        for pairs in 0..=ALL_PAIRS {
            let got = normals_sorted(&[11; 8], &[4; 8], &periods, &draw, pairs);
            for i in 0..8 {
                let want = if draw[i] {
                    normals_of(11, 4, periods[i], pairs)
                } else {
                    [0.0; CHANNELS]
                };
                assert_eq!(
                    got[i].map(f64::to_bits),
                    want.map(f64::to_bits),
                    "{i} {pairs}"
                );
            }
        }
    }

    #[test]
    fn normals_of_several_samples_are_each_samples_bitwise() {
        let seeds = [7, 7, 9, 7, 1, 7, 7, 3];
        let samples = [0, 1, 2, 3, 4, 5, 6, 7];
        let draw = [true, true, false, true, true, true, false, true];
        for period in [0, 1, 17, 1 << 40] {
            let got = normals_sorted(&seeds, &samples, &[period; 8], &draw, ALL_PAIRS);
            for i in 0..8 {
                let want = if draw[i] {
                    normals(seeds[i], samples[i], period)
                } else {
                    [0.0; CHANNELS]
                };
                assert_eq!(
                    got[i].map(f64::to_bits),
                    want.map(f64::to_bits),
                    "{i} {period}"
                );
            }
        }
        let four = normals_sorted(&[5; 4], &[0, 1, 2, 3], &[3; 4], &[true; 4], ALL_PAIRS);
        assert_eq!(
            four[2].map(f64::to_bits),
            normals(5, 2, 3).map(f64::to_bits)
        );
    }

    #[test]
    fn normals_into_of_many_streams_are_each_streams_bitwise() {
        // Stream counts that fill none, some and all of the vectors of lanes, mixed keys and
        // periods, streams not drawn, every subset of pairs; a sentinel shows what is untouched.
        const SENTINEL: f64 = 7.5;
        let mut scratch = SortScratch::default();
        for n in [1, 3, 8, 13, 40, MAX_STREAMS] {
            let seeds: Vec<u64> = (0..n as u64)
                .map(|s| [7, u64::MAX, 3][s as usize % 3])
                .collect();
            let samples: Vec<u64> = (0..n as u64).map(|s| s % 5).collect();
            let periods: Vec<u64> = (0..n as u64).map(|s| 1000 + s / 5).collect();
            let draw: Vec<bool> = (0..n).map(|s| s % 7 != 3).collect();
            for pairs in 0..=ALL_PAIRS {
                let mut out = vec![[SENTINEL; CHANNELS]; n + 1];
                normals_sorted_into(
                    &seeds,
                    &samples,
                    &periods,
                    &draw,
                    pairs,
                    &mut out,
                    &mut scratch,
                );
                for s in 0..n {
                    let want = normals_of(seeds[s], samples[s], periods[s], pairs);
                    for c in 0..CHANNELS {
                        let expect = if draw[s] && pairs & (1 << (c / 2)) != 0 {
                            want[c]
                        } else {
                            SENTINEL
                        };
                        assert_eq!(out[s][c].to_bits(), expect.to_bits(), "{n} {pairs} {s} {c}");
                    }
                }
                assert_eq!(out[n], [SENTINEL; CHANNELS], "past the streams");
            }
        }
    }

    #[test]
    #[should_panic(expected = "at most 64 streams")]
    fn more_streams_than_the_scratch_holds_are_refused() {
        let n = MAX_STREAMS + 1;
        let mut out = vec![[0.0; CHANNELS]; n];
        normals_sorted_into(
            &vec![0; n],
            &vec![0; n],
            &vec![0; n],
            &vec![true; n],
            ALL_PAIRS,
            &mut out,
            &mut SortScratch::default(),
        );
    }

    #[test]
    fn normals_depend_on_every_key_part() {
        let base = normals(7, 3, 11);
        assert_ne!(base, normals(8, 3, 11));
        assert_ne!(base, normals(7, 4, 11));
        assert_ne!(base, normals(7, 3, 12));
        assert_eq!(base, normals(7, 3, 11));
        assert!(base.iter().all(|z| z.is_finite()));
    }

    #[test]
    fn normals_have_unit_moments() {
        let n = 20_000u64;
        let (mut s, mut s2) = (0.0, 0.0);
        for k in 0..n {
            for z in normals(1, 0, k) {
                s += z;
                s2 += z * z;
            }
        }
        let m = (n as f64) * CHANNELS as f64;
        let mean = s / m;
        let var = s2 / m - mean * mean;
        // Standard errors: 1/sqrt(m) ~ 0.0025 for the mean, sqrt(2/m) ~ 0.0035 for the variance.
        assert!(mean.abs() < 0.0125, "mean {mean}");
        assert!((var - 1.0).abs() < 0.0175, "variance {var}");
    }
}
