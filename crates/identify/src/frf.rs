//! The frequency response from the logged torque to the logged rate and
//! its coherence, by Welch's method: Hann-windowed stretches of
//! [`nfft`] samples (about [`STRETCH_S`], whatever the log's rate)
//! overlapping by half, inside the axis's windows; `H = P_uy / P_uu`,
//! `coherence = |P_uy|^2 / (P_uu P_yy)`. It is drawn beside the fit, as
//! a picture to read, not as evidence that trust rests on: in closed loop
//! the torque carries the gyro's noise fed back through the controller,
//! which is not in the rate the plant made, so the coherence falls at
//! high frequency however well the axis is excited; and from fewer than
//! [`MIN_AVERAGES`] stretches it says nothing (from one it is 1 in every
//! bin by construction).

use std::f64::consts::PI;

use nalgebra::Complex;

/// A stretch's length [s]: bins 1.6 Hz apart or closer.
pub const STRETCH_S: f64 = 0.64;

/// Fewer stretches than this make a coherence that means nothing
/// (Welch's usual minimum).
pub const MIN_AVERAGES: usize = 8;

/// Samples per stretch at `fs` Hz: the power of two at or above
/// [`STRETCH_S`] of samples, 64 to 65,536.
pub fn nfft(fs: f64) -> usize {
    let n = (STRETCH_S * fs).clamp(64.0, 65_536.0) as usize;
    n.next_power_of_two()
}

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

/// Welch's estimate over `windows`; None where no window holds [`nfft`]
/// samples.
pub fn estimate(u: &[f64], y: &[f64], windows: &[(usize, usize)], fs: f64) -> Option<Frf> {
    let n = nfft(fs);
    let bins = n / 2;
    let hann: Vec<f64> = (0..n)
        .map(|k| 0.5 - 0.5 * (2.0 * PI * k as f64 / n as f64).cos())
        .collect();
    // The DFT's twiddles, once.
    let twiddle: Vec<Complex<f64>> = (0..n)
        .map(|k| Complex::from_polar(1.0, -2.0 * PI * k as f64 / n as f64))
        .collect();
    let mut puu = vec![0.0; bins];
    let mut pyy = vec![0.0; bins];
    let mut puy = vec![Complex::new(0.0, 0.0); bins];
    let mut averages = 0;
    let (mut uw, mut yw) = (vec![0.0; n], vec![0.0; n]);
    for &(a, b) in windows {
        let mut s = a;
        while s + n <= b {
            let mean = |v: &[f64]| v.iter().sum::<f64>() / n as f64;
            let (mu, my) = (mean(&u[s..s + n]), mean(&y[s..s + n]));
            for k in 0..n {
                uw[k] = (u[s + k] - mu) * hann[k];
                yw[k] = (y[s + k] - my) * hann[k];
            }
            for (f, ((pu, py), pc)) in puu.iter_mut().zip(&mut pyy).zip(&mut puy).enumerate() {
                let bin = f + 1;
                let (mut fu, mut fy) = (Complex::new(0.0, 0.0), Complex::new(0.0, 0.0));
                for k in 0..n {
                    let t = twiddle[(bin * k) % n];
                    fu += t * uw[k];
                    fy += t * yw[k];
                }
                *pu += fu.norm_sqr();
                *py += fy.norm_sqr();
                *pc += fu.conj() * fy;
            }
            averages += 1;
            s += n / 2;
        }
    }
    if averages == 0 {
        return None;
    }
    let hz = (1..=bins).map(|b| b as f64 * fs / n as f64).collect();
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
