//! The flight stack's low-pass filters, as PX4 runs them (spec 7d): the
//! gyro's second-order Butterworth (`math::LowPassFilter2p`, IMU_GYRO_CUTOFF)
//! and the first-order `AlphaFilter` of the derivative path
//! (IMU_DGYRO_CUTOFF) and the yaw torque (MC_YAW_TQ_CUTOFF), lane by lane,
//! with their frequency responses for the margins. PX4 computes in f32; the
//! model keeps f64.

use std::f64::consts::PI;

use nalgebra::Complex;

use crate::lanes::Lanes;

/// The coefficients of PX4's `LowPassFilter2p`: a Butterworth low-pass
/// discretised by the bilinear transform with the cutoff prewarped, run in
/// direct form II.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowPass2p {
    b0: f64,
    b1: f64,
    b2: f64,
    a1: f64,
    a2: f64,
}

impl LowPass2p {
    /// The filter at `cutoff_hz` for samples at `sample_hz`, as
    /// `set_cutoff_frequency` builds it; `None` (PX4 disables the filter:
    /// samples pass through) when the cutoff is not positive or not below
    /// the Nyquist rate.
    pub fn new(sample_hz: f64, cutoff_hz: f64) -> Option<Self> {
        if !(sample_hz > 0.0 && cutoff_hz > 0.0 && cutoff_hz < sample_hz / 2.0) {
            return None;
        }
        let fc = cutoff_hz.max(sample_hz * 0.001);
        let ohm = (PI / (sample_hz / fc)).tan();
        let c = 1.0 + 2.0 * (PI / 4.0).cos() * ohm + ohm * ohm;
        let b0 = ohm * ohm / c;
        Some(Self {
            b0,
            b1: 2.0 * b0,
            b2: b0,
            a1: 2.0 * (ohm * ohm - 1.0) / c,
            a2: (1.0 - 2.0 * (PI / 4.0).cos() * ohm + ohm * ohm) / c,
        })
    }

    /// `(b0, b1, b2, a1, a2)`: `d0 = x - a1 d1 - a2 d2`, `y = b0 d0 + b1 d1 + b2 d2`.
    pub fn coefficients(&self) -> (f64, f64, f64, f64, f64) {
        (self.b0, self.b1, self.b2, self.a1, self.a2)
    }

    /// H(z) at `z = exp(j w ts)`: `(b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2)`.
    pub fn response(&self, w: f64, ts: f64) -> Complex<f64> {
        let z1 = Complex::from_polar(1.0, -w * ts);
        let z2 = z1 * z1;
        (self.b0 + z1 * self.b1 + z2 * self.b2) / (1.0 + z1 * self.a1 + z2 * self.a2)
    }
}

/// A [`LowPass2p`]'s two delay elements, lane by lane (zero: the filter
/// at rest on a zero input, as the gyro reads at hover).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowPass2pState<const L: usize> {
    d1: Lanes<L>,
    d2: Lanes<L>,
}

impl<const L: usize> Default for LowPass2pState<L> {
    fn default() -> Self {
        Self {
            d1: Lanes::splat(0.0),
            d2: Lanes::splat(0.0),
        }
    }
}

impl<const L: usize> LowPass2pState<L> {
    /// Filters one sample of every lane, as `apply` does.
    #[inline(always)]
    pub fn apply(&mut self, f: &LowPass2p, x: Lanes<L>) -> Lanes<L> {
        let d0 = x - self.d1 * f.a1 - self.d2 * f.a2;
        let y = d0 * f.b0 + self.d1 * f.b1 + self.d2 * f.b2;
        self.d2 = self.d1;
        self.d1 = d0;
        y
    }

    /// Lane i is lane `from[i]` of `self`.
    pub fn gathered<const M: usize>(&self, from: &[usize; M]) -> LowPass2pState<M> {
        LowPass2pState {
            d1: self.d1.gather(from),
            d2: self.d2.gather(from),
        }
    }
}

/// The coefficient of PX4's first-order `AlphaFilter`, `y += alpha (x - y)`,
/// at sample period `ts`: `alpha = ts / (ts + 1/(2 pi fc))`; 1 (no filter)
/// when the cutoff is 0 or at or past the Nyquist rate.
pub fn alpha(cutoff_hz: f64, ts: f64) -> f64 {
    if cutoff_hz > 0.0 && cutoff_hz < 0.5 / ts {
        ts / (ts + 1.0 / (2.0 * PI * cutoff_hz))
    } else {
        1.0
    }
}

/// The `AlphaFilter`'s H(z) = alpha / (1 - (1 - alpha) z^-1) at `z = exp(j w ts)`.
pub fn alpha_response(alpha: f64, w: f64, ts: f64) -> Complex<f64> {
    Complex::new(alpha, 0.0) / (1.0 - Complex::from_polar(1.0 - alpha, -w * ts))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_butterworth_is_3_db_down_at_its_cutoff() {
        // A Butterworth's |H| is 1/sqrt(2) at its cutoff, and the bilinear
        // transform with prewarping keeps that point where it is.
        for (fs, fc) in [(400.0, 40.0), (1000.0, 30.0), (8000.0, 2000.0)] {
            let f = LowPass2p::new(fs, fc).unwrap();
            let ts = 1.0 / fs;
            let at = |hz: f64| f.response(2.0 * PI * hz, ts).norm();
            let db = 20.0 * at(fc).log10();
            assert!(
                (db + 10.0 * 2f64.log10()).abs() < 1e-9,
                "{fs} Hz / {fc} Hz: {db} dB"
            );
            assert!((at(0.0) - 1.0).abs() < 1e-12, "unit DC gain");
            // The bilinear transform maps the analog Butterworth's
            // 1/sqrt(1 + (w/wc)^4) onto tan(w ts/2) / tan(wc ts/2).
            for hz in [1.0, fc / 2.0, 1.5 * fc, 0.45 * fs] {
                let r = (PI * hz * ts).tan() / (PI * fc * ts).tan();
                let want = 1.0 / (1.0 + r.powi(4)).sqrt();
                assert!(
                    (at(hz) - want).abs() < 1e-12,
                    "{hz} Hz: {} vs {want}",
                    at(hz)
                );
            }
        }
    }

    #[test]
    fn the_recursion_has_the_response_it_claims() {
        // A sinusoid at 40 Hz through the 400 Hz filter settles to the
        // amplitude |H| of the transfer function.
        let (fs, fc, hz) = (400.0, 40.0, 40.0);
        let f = LowPass2p::new(fs, fc).unwrap();
        let mut s = LowPass2pState::<1>::default();
        let mut peak: f64 = 0.0;
        for k in 0..4000 {
            let y = s
                .apply(&f, Lanes([(2.0 * PI * hz * k as f64 / fs).sin()]))
                .0[0];
            if k > 2000 {
                peak = peak.max(y.abs());
            }
        }
        // 40 Hz at 400 Hz is 10 samples a period: the samples hit the peak.
        let want = f.response(2.0 * PI * hz, 1.0 / fs).norm();
        assert!((peak - want).abs() < 2e-3, "{peak} vs {want}");
        assert!((want - 0.5f64.sqrt()).abs() < 1e-9);
    }

    #[test]
    fn a_cutoff_past_nyquist_disables_the_filter_as_px4_does() {
        assert!(LowPass2p::new(400.0, 200.0).is_none());
        assert!(LowPass2p::new(400.0, 0.0).is_none());
        assert!(LowPass2p::new(400.0, f64::NAN).is_none());
        assert_eq!(alpha(0.0, 0.0025), 1.0);
        assert_eq!(alpha(300.0, 0.0025), 1.0);
    }

    #[test]
    fn the_first_order_filter_is_its_recursion() {
        let (ts, a) = (0.0025, alpha(2.0, 0.0025));
        // y_k = (1 - a) y_{k-1} + a x_k on a unit step: 1 - (1 - a)^(k+1).
        let mut y = 0.0;
        for k in 0..50 {
            y += a * (1.0 - y);
            assert!((y - (1.0 - (1.0 - a).powi(k + 1))).abs() < 1e-12);
        }
        assert!((alpha_response(a, 0.0, ts).norm() - 1.0).abs() < 1e-12);
    }
}
