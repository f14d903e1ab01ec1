//! fp16 quantisation of the trained weights for the flash image: round to
//! nearest even, saturating at ±65504 instead of overflowing to infinity, with
//! counts of every value that lost something (overflow, underflow to zero or
//! to a subnormal, relative error above [`REL_PRECISION`]), which `dpvo
//! export` reports per tensor; a non-finite weight is refused.

use half::f16;
use serde::Serialize;

/// Relative rounding error above which a value counts as having lost precision.
pub const REL_PRECISION: f64 = 1e-3;

/// The largest finite f16, the saturation value of overflowing weights.
pub const F16_MAX: f32 = 65504.0;

/// Quantisation counts of one tensor or a whole image.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct QuantStats {
    /// Values.
    pub values: usize,
    /// Nonzero values.
    pub nonzero: usize,
    /// `|w| > 65504`, saturated to `±65504`.
    pub overflow: usize,
    /// Nonzero values that became `±0`.
    pub underflow_to_zero: usize,
    /// Nonzero values that became f16 subnormals.
    pub underflow_to_subnormal: usize,
    /// Nonzero values with relative rounding error above [`REL_PRECISION`].
    pub lost_precision: usize,
    /// Largest `|w|` (f32, before rounding).
    pub max_abs: f32,
    /// Largest relative rounding error over all nonzero values.
    pub max_rel_err: f64,
    /// Largest relative rounding error over the values whose f16 is normal and
    /// not saturated (at most 2⁻¹¹).
    pub max_rel_err_normal: f64,
    /// Mean relative rounding error over the nonzero values.
    pub mean_rel_err: f64,
}

impl QuantStats {
    /// Whether any value overflowed, underflowed or lost precision.
    pub fn flagged(&self) -> bool {
        self.overflow + self.underflow_to_zero + self.underflow_to_subnormal + self.lost_precision > 0
    }

    /// Adds `o`'s counts to these.
    pub fn merge(&mut self, o: &QuantStats) {
        let n = self.nonzero + o.nonzero;
        if n > 0 {
            self.mean_rel_err = (self.mean_rel_err * self.nonzero as f64 + o.mean_rel_err * o.nonzero as f64) / n as f64;
        }
        self.values += o.values;
        self.nonzero = n;
        self.overflow += o.overflow;
        self.underflow_to_zero += o.underflow_to_zero;
        self.underflow_to_subnormal += o.underflow_to_subnormal;
        self.lost_precision += o.lost_precision;
        self.max_abs = self.max_abs.max(o.max_abs);
        self.max_rel_err = self.max_rel_err.max(o.max_rel_err);
        self.max_rel_err_normal = self.max_rel_err_normal.max(o.max_rel_err_normal);
    }
}

/// f16 of `w`: round to nearest even, saturating at `±65504`.
pub fn to_f16(w: f32) -> f16 {
    if w.abs() > F16_MAX {
        f16::from_f32(F16_MAX.copysign(w))
    } else {
        f16::from_f32(w)
    }
}

/// Quantises `values` to f16 ([`to_f16`]) with their statistics; `Err` with the
/// number of non-finite values when there are any.
pub fn quantise(values: &[f32]) -> Result<(Vec<f16>, QuantStats), usize> {
    let bad = values.iter().filter(|v| !v.is_finite()).count();
    if bad > 0 {
        return Err(bad);
    }
    let mut s = QuantStats { values: values.len(), ..QuantStats::default() };
    let mut sum_rel = 0.0f64;
    let q: Vec<f16> = values
        .iter()
        .map(|&w| {
            let h = to_f16(w);
            s.max_abs = s.max_abs.max(w.abs());
            if w != 0.0 {
                s.nonzero += 1;
                let rel = ((h.to_f32() as f64 - w as f64) / w as f64).abs();
                sum_rel += rel;
                s.max_rel_err = s.max_rel_err.max(rel);
                let saturated = w.abs() > F16_MAX;
                if saturated {
                    s.overflow += 1;
                } else if !h.is_normal() && h.to_f32() != 0.0 {
                    s.underflow_to_subnormal += 1;
                } else if h.to_f32() == 0.0 {
                    s.underflow_to_zero += 1;
                } else {
                    s.max_rel_err_normal = s.max_rel_err_normal.max(rel);
                }
                if rel > REL_PRECISION {
                    s.lost_precision += 1;
                }
            }
            h
        })
        .collect();
    if s.nonzero > 0 {
        s.mean_rel_err = sum_rel / s.nonzero as f64;
    }
    Ok((q, s))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Saturation instead of infinity, each kind of loss counted, a
    /// non-finite value refused, and round to nearest even.
    #[test]
    fn quantisation_statistics_count_overflow_underflow_and_precision() {
        let v = [0.0, 1.0, -70000.0, 65510.0, 1e-9, 5e-5, -1e-6, 0.1, 1.0e-4];
        let (q, s) = quantise(&v).unwrap();
        assert_eq!(q[2].to_f32(), -65504.0, "saturated, not -inf");
        assert_eq!(q[3].to_f32(), 65504.0);
        assert_eq!((s.values, s.nonzero), (9, 8));
        assert_eq!(s.overflow, 2);
        assert_eq!(s.underflow_to_zero, 1); // 1e-9
        assert_eq!(s.underflow_to_subnormal, 2); // 5e-5, -1e-6
        let sub = |h: half::f16| !h.is_normal() && h.to_f32() != 0.0;
        assert!(sub(q[5]) && sub(q[6]));
        // -70000 (6 %), 1e-9 (100 %) and -1e-6 (1.3 %) lose more than 1e-3; 65510
        // (9e-5), 5e-5 (≤ 6e-4 with subnormal spacing 2^-24) and the normal values do not.
        assert_eq!(s.lost_precision, 3);
        assert!(s.max_rel_err_normal <= 2f64.powi(-11));
        assert_eq!(s.max_rel_err, 1.0);
        assert_eq!(quantise(&[1.0, f32::NAN, f32::INFINITY]), Err(2));
        // Round to nearest even: 1 + 2^-11 is halfway between 1 and 1 + 2^-10.
        assert_eq!(to_f16(1.0 + 2f32.powi(-11)).to_f32(), 1.0);
        assert_eq!(to_f16(1.0 + 3.0 * 2f32.powi(-11)).to_f32(), 1.0 + 2.0 * 2f32.powi(-10));
    }

    /// Merging keeps the mean over the nonzero values of both parts.
    #[test]
    fn merge_weighs_the_mean_by_nonzero_values() {
        let (_, a) = quantise(&[0.1, 0.0]).unwrap();
        let (_, b) = quantise(&[0.3, 0.7, 0.9]).unwrap();
        let (_, all) = quantise(&[0.1, 0.0, 0.3, 0.7, 0.9]).unwrap();
        let mut m = a.clone();
        m.merge(&b);
        assert_eq!((m.values, m.nonzero, m.max_abs), (all.values, all.nonzero, all.max_abs));
        assert!((m.mean_rel_err - all.mean_rel_err).abs() < 1e-15, "{} vs {}", m.mean_rel_err, all.mean_rel_err);
    }
}
