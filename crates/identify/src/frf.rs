//! The frequency response from the logged torque to the logged rate and
//! its coherence, by Welch's method: Hann-windowed stretches of
//! [`NFFT`] samples overlapping by half, inside the axis's windows;
//! `H = P_uy / P_uu`, `coherence = |P_uy|^2 / (P_uu P_yy)`. Where the
//! coherence is near 1 the logged rate is a linear response to the
//! torque at that frequency and the model's curve can be judged there.

use std::f64::consts::PI;

use nalgebra::Complex;

/// Samples per stretch.
pub const NFFT: usize = 256;

/// An estimated response.
#[derive(Debug, Clone)]
pub struct Frf {
    /// Frequencies [Hz], from the first bin above 0 to Nyquist.
    pub hz: Vec<f64>,
    /// H(f) from torque to rate.
    pub response: Vec<Complex<f64>>,
    /// Coherence, in [0, 1].
    pub coherence: Vec<f64>,
    /// Stretches averaged.
    pub averages: usize,
}

impl Frf {
    /// The highest frequency up to which every bin's coherence is at
    /// least `level` [Hz] (0 where the first bin's is not).
    pub fn coherent_band_hz(&self, level: f64) -> f64 {
        self.hz
            .iter()
            .zip(&self.coherence)
            .take_while(|(_, c)| **c >= level)
            .last()
            .map_or(0.0, |(h, _)| *h)
    }
}

/// Welch's estimate over `windows`; None where no window holds [`NFFT`]
/// samples.
pub fn estimate(u: &[f64], y: &[f64], windows: &[(usize, usize)], fs: f64) -> Option<Frf> {
    let bins = NFFT / 2;
    let hann: Vec<f64> = (0..NFFT)
        .map(|k| 0.5 - 0.5 * (2.0 * PI * k as f64 / NFFT as f64).cos())
        .collect();
    // The DFT's twiddles, once.
    let twiddle: Vec<Complex<f64>> = (0..NFFT)
        .map(|k| Complex::from_polar(1.0, -2.0 * PI * k as f64 / NFFT as f64))
        .collect();
    let mut puu = vec![0.0; bins];
    let mut pyy = vec![0.0; bins];
    let mut puy = vec![Complex::new(0.0, 0.0); bins];
    let mut averages = 0;
    let (mut uw, mut yw) = (vec![0.0; NFFT], vec![0.0; NFFT]);
    for &(a, b) in windows {
        let mut s = a;
        while s + NFFT <= b {
            let mean = |v: &[f64]| v.iter().sum::<f64>() / NFFT as f64;
            let (mu, my) = (mean(&u[s..s + NFFT]), mean(&y[s..s + NFFT]));
            for k in 0..NFFT {
                uw[k] = (u[s + k] - mu) * hann[k];
                yw[k] = (y[s + k] - my) * hann[k];
            }
            for (f, ((pu, py), pc)) in puu.iter_mut().zip(&mut pyy).zip(&mut puy).enumerate() {
                let bin = f + 1;
                let (mut fu, mut fy) = (Complex::new(0.0, 0.0), Complex::new(0.0, 0.0));
                for k in 0..NFFT {
                    let t = twiddle[(bin * k) % NFFT];
                    fu += t * uw[k];
                    fy += t * yw[k];
                }
                *pu += fu.norm_sqr();
                *py += fy.norm_sqr();
                *pc += fu.conj() * fy;
            }
            averages += 1;
            s += NFFT / 2;
        }
    }
    if averages == 0 {
        return None;
    }
    let hz = (1..=bins).map(|b| b as f64 * fs / NFFT as f64).collect();
    let response = puu
        .iter()
        .zip(&puy)
        .map(|(&pu, &pc)| {
            if pu > 0.0 {
                pc / pu
            } else {
                Complex::new(0.0, 0.0)
            }
        })
        .collect();
    let coherence = puu
        .iter()
        .zip(&pyy)
        .zip(&puy)
        .map(|((&pu, &py), pc)| {
            if pu > 0.0 && py > 0.0 {
                (pc.norm_sqr() / (pu * py)).clamp(0.0, 1.0)
            } else {
                0.0
            }
        })
        .collect();
    Some(Frf {
        hz,
        response,
        coherence,
        averages,
    })
}
