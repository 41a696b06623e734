//! Additive input disturbances d(t) on (F1, F2, T), applied at the plant.

use nalgebra::Vector3;

use crate::error::{all_finite, Error, Result};

/// Number of parameters per input channel: constant, step amplitude, step time, sine amplitude,
/// sine frequency [rad/s], sine phase [rad].
pub const PER_INPUT: usize = 6;

/// `d_i(t) = c_i + A_i [t >= t_i] + B_i sin(w_i t + phi_i)` for each input i.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Disturbance {
    p: [[f64; PER_INPUT]; 3],
    active: bool,
}

impl Default for Disturbance {
    fn default() -> Self {
        Disturbance::none()
    }
}

impl Disturbance {
    /// No disturbance.
    pub const fn none() -> Self {
        Disturbance {
            p: [[0.0; PER_INPUT]; 3],
            active: false,
        }
    }

    /// From 18 values, row-major `[input][constant, step_amp, step_time, sin_amp, sin_freq, sin_phase]`.
    pub fn from_slice(v: &[f64]) -> Result<Self> {
        if v.len() != 3 * PER_INPUT {
            return Err(Error::invalid(
                "disturbance",
                format!("expected {} values, got {}", 3 * PER_INPUT, v.len()),
            ));
        }
        all_finite("disturbance", v)?;
        let mut p = [[0.0; PER_INPUT]; 3];
        for (i, row) in p.iter_mut().enumerate() {
            row.copy_from_slice(&v[i * PER_INPUT..(i + 1) * PER_INPUT]);
        }
        let active = v
            .iter()
            .enumerate()
            .any(|(j, x)| j % PER_INPUT != 2 && *x != 0.0);
        Ok(Disturbance { p, active })
    }

    /// Whether any channel is non-zero.
    #[inline]
    pub fn is_active(&self) -> bool {
        self.active
    }

    /// d(t).
    #[inline]
    pub fn eval(&self, t: f64) -> Vector3<f64> {
        if !self.active {
            return Vector3::zeros();
        }
        let mut d = Vector3::zeros();
        for i in 0..3 {
            let [c, a, ts, b, w, ph] = self.p[i];
            let mut v = c;
            if a != 0.0 && t >= ts {
                v += a;
            }
            if b != 0.0 {
                v += b * (w * t + ph).sin();
            }
            d[i] = v;
        }
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evaluates_each_kind() {
        let mut v = [0.0; 18];
        v[0] = 1.0; // F1 constant
        v[PER_INPUT + 1] = 2.0; // F2 step of 2 at t = 5
        v[PER_INPUT + 2] = 5.0;
        v[2 * PER_INPUT + 3] = 0.5; // T sine
        v[2 * PER_INPUT + 4] = 2.0;
        let d = Disturbance::from_slice(&v).unwrap();
        let a = d.eval(1.0);
        assert_eq!(a[0], 1.0);
        assert_eq!(a[1], 0.0);
        assert!((a[2] - 0.5 * 2.0f64.sin()).abs() < 1e-15);
        assert_eq!(d.eval(5.0)[1], 2.0);
        assert!(!Disturbance::from_slice(&[0.0; 18]).unwrap().is_active());
        assert!(Disturbance::from_slice(&[0.0; 17]).is_err());
    }
}
