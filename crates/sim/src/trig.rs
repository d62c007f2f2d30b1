//! Sine and cosine of many angles at once, the rollout's hottest arithmetic
//! (the three Euler angles at the four RK4 stages, per rollout of a batch).
//! fdlibm's range reduction and minimax kernels, evaluated branch-free so
//! the compiler keeps the loop in vector registers; within a few ulp of libm,
//! which the straightforward dynamics call.

/// Beyond this |angle| [rad] the two-term reduction by pi/2 loses accuracy;
/// such angles (a vehicle spinning for hours), and NaN, go to libm.
const POLY_LIMIT: f64 = 1.0e5;

/// `s[j][l], c[j][l] = sin a[j][l], cos a[j][l]`: N angles of L lanes.
#[inline(always)]
pub fn sin_cos<const N: usize, const L: usize>(
    a: &[[f64; L]; N],
    s: &mut [[f64; L]; N],
    c: &mut [[f64; L]; N],
) {
    // One flat loop, so that it vectorises whatever N and L are.
    let (a, s, c) = (a.as_flattened(), s.as_flattened_mut(), c.as_flattened_mut());
    let mut in_range = true;
    for i in 0..a.len() {
        in_range &= a[i].abs() < POLY_LIMIT;
        (s[i], c[i]) = poly_sin_cos(a[i]);
    }
    if !in_range {
        for i in 0..a.len() {
            if a[i].is_nan() || a[i].abs() >= POLY_LIMIT {
                (s[i], c[i]) = a[i].sin_cos();
            }
        }
    }
}

// fdlibm (Sun Microsystems, 1993; also musl and FreeBSD's msun): the
// Cody-Waite splitting of pi/2 from e_rem_pio2.c and the minimax
// polynomials of k_sin.c and k_cos.c, each within 1 ulp on [-pi/4, pi/4]
// (written here in their shortest round-trip form: the same doubles).
const INV_PIO2: f64 = std::f64::consts::FRAC_2_PI;
const PIO2_1: f64 = 1.570_796_326_734_125_6;
const PIO2_1T: f64 = 6.077_100_506_506_192e-11;
const S1: f64 = -1.666_666_666_666_663_2e-1;
const S2: f64 = 8.333_333_333_322_49e-3;
const S3: f64 = -1.984_126_982_985_795e-4;
const S4: f64 = 2.755_731_370_707_006_8e-6;
const S5: f64 = -2.505_076_025_340_686_3e-8;
const S6: f64 = 1.589_690_995_211_55e-10;
const C1: f64 = 4.166_666_666_666_66e-2;
const C2: f64 = -1.388_888_888_887_411e-3;
const C3: f64 = 2.480_158_728_947_673e-5;
const C4: f64 = -2.755_731_435_139_066_3e-7;
const C5: f64 = 2.087_572_321_298_175e-9;
const C6: f64 = -1.135_964_755_778_819_5e-11;
/// 1.5 * 2^52: adding and subtracting it rounds to the nearest integer, and
/// the sum's low mantissa bits hold that integer (its quadrant).
const ROUNDER: f64 = 6_755_399_441_055_744.0;

/// sin and cos for |x| < [`POLY_LIMIT`], with no branches (the quadrant is
/// selected by bit masks), so that loops over it vectorise.
#[inline(always)]
fn poly_sin_cos(x: f64) -> (f64, f64) {
    // x = n pi/2 + r, |r| <= pi/4 (a hair more after rounding).
    let shifted = x * INV_PIO2 + ROUNDER;
    let n = shifted - ROUNDER;
    let quadrant = shifted.to_bits() & 3;
    // n pi/2 in two parts: n * PIO2_1 is exact for |n| < 2^20.
    let r = (x - n * PIO2_1) - n * PIO2_1T;
    let z = r * r;
    let sin_r = r + r * z * (S1 + z * (S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)))));
    let half_z = 0.5 * z;
    let w = 1.0 - half_z;
    let tail = z * z * (C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * C6)))));
    let cos_r = w + (((1.0 - w) - half_z) + tail);
    // Quadrant q: sin x = (sin r, cos r, -sin r, -cos r)[q], and
    // cos x = (cos r, -sin r, -cos r, sin r)[q].
    let swap = (quadrant & 1).wrapping_neg();
    let sin_sign = (quadrant & 2) << 62;
    let cos_sign = ((quadrant + 1) & 2) << 62;
    let (sb, cb) = (sin_r.to_bits(), cos_r.to_bits());
    (
        f64::from_bits(((sb & !swap) | (cb & swap)) ^ sin_sign),
        f64::from_bits(((cb & !swap) | (sb & swap)) ^ cos_sign),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn both(a: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let (mut s, mut c) = (vec![0.0; a.len()], vec![0.0; a.len()]);
        for (i, &x) in a.iter().enumerate() {
            let (mut si, mut ci) = ([[0.0]], [[0.0]]);
            sin_cos(&[[x]], &mut si, &mut ci);
            (s[i], c[i]) = (si[0][0], ci[0][0]);
        }
        (s, c)
    }

    #[test]
    fn agrees_with_libm_across_quadrants() {
        // A dense sweep over +-20 rad and a few large angles, both signs.
        let mut angles: Vec<f64> = (-200_000..=200_000).map(|i| f64::from(i) * 1e-4).collect();
        angles.extend([1e-300, -1e-300, 0.0, -0.0, 1234.5678, -98765.4321, 99_999.9]);
        let (s, c) = both(&angles);
        let (mut worst, mut abs_worst) = (0.0f64, 0.0f64);
        for (i, a) in angles.iter().enumerate() {
            let (rs, rc) = a.sin_cos();
            for (got, want) in [(s[i], rs), (c[i], rc)] {
                abs_worst = abs_worst.max((got - want).abs());
                // Relative error means something away from the zeros.
                if want.abs() > 1e-3 {
                    worst = worst.max((got - want).abs() / (f64::EPSILON * want.abs()));
                }
            }
        }
        assert!(worst <= 4.0, "worst {worst} ulp");
        assert!(
            abs_worst <= 4.0 * f64::EPSILON,
            "worst absolute {abs_worst:e}"
        );
    }

    #[test]
    fn exact_where_libm_is_exact() {
        let (s, c) = both(&[0.0, -1e-200, 1e-200]);
        assert_eq!(s, [0.0, -1e-200, 1e-200]);
        assert_eq!(c, [1.0; 3]);
    }

    #[test]
    fn large_and_non_finite_angles_fall_back_to_libm_alone() {
        let a = [[2e5, 0.1], [f64::NAN, 0.2], [f64::INFINITY, -3e7]];
        let (mut s, mut c) = ([[0.0; 2]; 3], [[0.0; 2]; 3]);
        sin_cos(&a, &mut s, &mut c);
        let (a, s, c) = (a.as_flattened(), s.as_flattened(), c.as_flattened());
        for i in 0..a.len() {
            let (rs, rc) = a[i].sin_cos();
            if a[i].abs() < POLY_LIMIT {
                // In-range lanes keep the polynomial whatever their neighbours.
                assert_eq!((s[i], c[i]), poly_sin_cos(a[i]));
            } else {
                assert_eq!(s[i].to_bits(), rs.to_bits());
                assert_eq!(c[i].to_bits(), rc.to_bits());
            }
        }
    }
}
