//! Physical parameters of the PPR robot.

use crate::error::{positive, Result};

/// Physical parameters in SI units (paper, Section 2).
///
/// Field names spell out the paper's symbols: `mass_base` = M, `mass_tip` = m, `length` = l,
/// `inertia` = I, `stiffness` = K.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    /// M, base mass [kg].
    pub mass_base: f64,
    /// m, arm tip point mass [kg].
    pub mass_tip: f64,
    /// l, arm length [m].
    pub length: f64,
    /// I, body moment of inertia [kg m^2].
    pub inertia: f64,
    /// K, torsional spring coefficient [N m / rad].
    pub stiffness: f64,
}

impl Default for Params {
    /// The project's documented defaults: M=5, m=0.5, l=0.4, I=0.2, K=2.
    fn default() -> Self {
        Params {
            mass_base: 5.0,
            mass_tip: 0.5,
            length: 0.4,
            inertia: 0.2,
            stiffness: 2.0,
        }
    }
}

impl Params {
    /// Validated construction: every value finite and > 0.
    pub fn new(
        mass_base: f64,
        mass_tip: f64,
        length: f64,
        inertia: f64,
        stiffness: f64,
    ) -> Result<Self> {
        Ok(Params {
            mass_base: positive("M", mass_base)?,
            mass_tip: positive("m", mass_tip)?,
            length: positive("l", length)?,
            inertia: positive("I", inertia)?,
            stiffness: positive("K", stiffness)?,
        })
    }

    /// From `[M, m, l, I, K]`.
    pub fn from_array(a: [f64; 5]) -> Result<Self> {
        Params::new(a[0], a[1], a[2], a[3], a[4])
    }

    /// As `[M, m, l, I, K]`.
    pub fn to_array(&self) -> [f64; 5] {
        [
            self.mass_base,
            self.mass_tip,
            self.length,
            self.inertia,
            self.stiffness,
        ]
    }

    /// M + m, the translational mass.
    #[inline]
    pub fn total_mass(&self) -> f64 {
        self.mass_base + self.mass_tip
    }

    /// m l.
    #[inline]
    pub fn ml(&self) -> f64 {
        self.mass_tip * self.length
    }

    /// m l^2, the arm's inertia about the joint.
    #[inline]
    pub fn ml2(&self) -> f64 {
        self.mass_tip * self.length * self.length
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_roundtrip() {
        let p = Params::default();
        assert_eq!(Params::from_array(p.to_array()).unwrap(), p);
    }

    #[test]
    fn rejects_bad_values_naming_the_field() {
        for (i, name) in ["M", "m", "l", "I", "K"].iter().enumerate() {
            for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
                let mut a = Params::default().to_array();
                a[i] = bad;
                let e = Params::from_array(a).unwrap_err();
                assert_eq!(e.field(), *name);
            }
        }
    }
}
