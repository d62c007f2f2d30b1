//! Fixed-step classical Runge-Kutta (RK4) on fixed-size state arrays: no
//! allocation, the stages live on the stack.

/// Advances `x` by one RK4 step of length `h` for `x' = f(t, x)`.
#[inline]
pub fn rk4_step<const N: usize>(
    x: &mut [f64; N],
    t: f64,
    h: f64,
    mut f: impl FnMut(f64, &[f64; N]) -> [f64; N],
) {
    let half = 0.5 * h;
    let k1 = f(t, x);
    let k2 = f(t + half, &offset(x, &k1, half));
    let k3 = f(t + half, &offset(x, &k2, half));
    let k4 = f(t + h, &offset(x, &k3, h));
    let sixth = h / 6.0;
    for i in 0..N {
        x[i] += sixth * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
    }
}

#[inline]
fn offset<const N: usize>(x: &[f64; N], k: &[f64; N], h: f64) -> [f64; N] {
    std::array::from_fn(|i| x[i] + h * k[i])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Error at t = 2 pi of x'' = -x integrated with n steps.
    fn oscillator_error(n: usize) -> f64 {
        let h = std::f64::consts::TAU / n as f64;
        let mut x = [1.0, 0.0];
        for k in 0..n {
            rk4_step(&mut x, k as f64 * h, h, |_, s| [s[1], -s[0]]);
        }
        ((x[0] - 1.0).powi(2) + x[1].powi(2)).sqrt()
    }

    #[test]
    fn error_falls_sixteen_fold_when_the_step_halves() {
        let ratio = oscillator_error(50) / oscillator_error(100);
        assert!((ratio - 16.0).abs() < 0.5, "ratio {ratio}");
    }
}
