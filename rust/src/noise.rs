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

/// One Philox4x64-10 block: four 64-bit outputs for `counter` under `key`.
#[inline]
pub fn philox4x64_10(counter: [u64; 4], key: [u64; 2]) -> [u64; 4] {
    let mut c = counter;
    let mut k = key;
    for round in 0..10 {
        if round > 0 {
            k = [k[0].wrapping_add(W0), k[1].wrapping_add(W1)];
        }
        let (hi0, lo0) = mulhilo(M0, c[0]);
        let (hi1, lo1) = mulhilo(M1, c[2]);
        c = [hi1 ^ c[1] ^ k[0], lo1, hi0 ^ c[3] ^ k[1], lo0];
    }
    c
}

/// The eight raw 64-bit words behind the normals of `(seed, sample, period)`.
#[inline]
pub fn raw_words(seed: u64, sample: u64, period: u64) -> [u64; CHANNELS] {
    let key = [seed, sample];
    let a = philox4x64_10([1, period, SENSOR_STREAM, 0], key);
    let b = philox4x64_10([2, period, SENSOR_STREAM, 0], key);
    [a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3]]
}

/// Eight independent standard normals for `(seed, sample, period)`, channel `j` at index `j`.
///
/// Pairs of words `(w[2i], w[2i+1])` become `u1 = ((w >> 11) + 1) 2^-53` in (0, 1] and
/// `u2 = (w >> 11) 2^-53` in [0, 1), then `r = sqrt(-2 ln u1)`, `z[2i] = r cos(2 pi u2)`,
/// `z[2i+1] = r sin(2 pi u2)` (Box–Muller), in exactly this order of IEEE operations.
pub fn normals(seed: u64, sample: u64, period: u64) -> [f64; CHANNELS] {
    const SCALE: f64 = 1.0 / 9_007_199_254_740_992.0; // 2^-53
    let w = raw_words(seed, sample, period);
    let mut z = [0.0; CHANNELS];
    for i in 0..CHANNELS / 2 {
        let u1 = ((w[2 * i] >> 11) + 1) as f64 * SCALE;
        let u2 = (w[2 * i + 1] >> 11) as f64 * SCALE;
        let r = (-2.0 * u1.ln()).sqrt();
        let a = std::f64::consts::TAU * u2;
        z[2 * i] = r * a.cos();
        z[2 * i + 1] = r * a.sin();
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
