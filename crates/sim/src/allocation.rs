//! PX4's control allocation for four upward rotors, as its control_allocator
//! computes it for a multicopter by default (CA_METHOD 2, automatic, which
//! picks sequential desaturation; MC_AIRMODE 0). The effectiveness is
//! ActuatorEffectivenessRotors' (FRD body frame, axis (0, 0, -1), PZ = 0):
//! rotor i gives roll torque `-CT py`, pitch `CT px`, yaw `CT KM` and thrust
//! `-CT` along z. ControlAllocator zeroes rows none of whose entries exceeds
//! 0.05; ControlAllocationPseudoInverse inverts the rest (pseudo-inverse) and
//! normalises the mixer's columns: roll and pitch share the larger of
//! `sqrt(|col|^2 / (n / 2))` (n its entries above 1e-3), yaw is divided by
//! its largest entry and thrust by the mean magnitude of its entries; entries
//! below 1e-3 are then zeroed. ControlAllocationSequentialDesaturation
//! (airmode off) mixes roll, pitch and thrust, may lower but not raise the
//! thrust to unsaturate, then reduces roll, then pitch, then adds yaw and
//! reduces it against an upper limit raised by 15 %, and lowers the thrust
//! again; ControlAllocator clips the result to [0, 1]. The thrust x and y
//! rows are zero for upward rotors, so only the four controls roll, pitch,
//! yaw and collective thrust matter here. PX4 computes in f32; the model
//! keeps f64.

use nalgebra::Matrix4;
use serde::{Deserialize, Serialize};

use crate::lanes::Lanes;
use crate::validate::Problems;

/// PX4's FLT_EPSILON, the threshold its normalisation compares with.
const FLT_EPSILON: f64 = f32::EPSILON as f64;
/// ControlAllocator zeroes an effectiveness row with no entry above this.
const WEAK_ROW: f64 = 0.05;
/// Mixer entries up to this are not counted for the roll/pitch scale, and
/// after normalising, entries below it are zeroed.
const SMALL_MIX: f64 = 1e-3;
/// computeDesaturationGain ignores actuators whose entry is below this.
const WEAK_DESATURATION: f64 = 0.2;
/// MINIMUM_YAW_MARGIN: mixYaw desaturates yaw against a maximum of 1 + this.
const MINIMUM_YAW_MARGIN: f64 = 0.15;

fn default_ct() -> f64 {
    AllocationRotor::DEFAULT_CT
}

/// One rotor as PX4's control allocator assumes it (CA_ROTORn_PX, _PY, _KM,
/// _CT); PZ = 0 and the axis straight up.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct AllocationRotor {
    /// CA_ROTORn_PX: position forward of the centre of mass [m].
    pub px: f64,
    /// CA_ROTORn_PY: position right of the centre of mass [m].
    pub py: f64,
    /// CA_ROTORn_KM: reaction torque per thrust [m], positive for a rotor
    /// turning counter-clockwise seen from above (it yaws the body nose
    /// right), negative for clockwise.
    pub km: f64,
    /// CA_ROTORn_CT: thrust coefficient; PX4's default 6.5 when absent. Only
    /// ratios between rotors survive the normalisation, but PX4 drops a row
    /// with no entry above 0.05 (so CT |KM| must exceed 0.05 for yaw).
    #[serde(default = "default_ct")]
    pub ct: f64,
}

impl AllocationRotor {
    /// PX4's default CA_ROTORn_CT.
    pub const DEFAULT_CT: f64 = 6.5;

    /// The CA_ROTORn parameters of PX4's airframe 4001_gz_x500 (CT left at
    /// its default): front right and rear left counter-clockwise, front left
    /// and rear right clockwise, in PX4's motor order.
    pub const GZ_X500: [AllocationRotor; 4] = [
        Self::x500(0.13, 0.22, 0.05),
        Self::x500(-0.13, -0.20, 0.05),
        Self::x500(0.13, -0.22, -0.05),
        Self::x500(-0.13, 0.20, -0.05),
    ];

    const fn x500(px: f64, py: f64, km: f64) -> Self {
        Self {
            px,
            py,
            km,
            ct: Self::DEFAULT_CT,
        }
    }

    /// Adds every problem of this rotor to `p`, below `path`: each value
    /// finite and within PX4's parameter range, CT > 0.
    pub fn validate(&self, path: &str, p: &mut Problems) {
        p.within(&format!("{path}.px"), self.px, -100.0, 100.0);
        p.within(&format!("{path}.py"), self.py, -100.0, 100.0);
        p.within(&format!("{path}.km"), self.km, -1.0, 1.0);
        p.positive(&format!("{path}.ct"), self.ct);
        if self.ct.is_finite() && self.ct > 100.0 {
            p.push(
                format!("{path}.ct"),
                format!("must be <= 100, got {}", self.ct),
            );
        }
    }
}

/// PX4's allocation for four rotors: the normalised pseudo-inverse mixer and
/// the effectiveness it inverts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Allocation {
    /// Mixer: actuator i x [roll, pitch, yaw, thrust up].
    m: [[f64; 4]; 4],
    /// Normalised effectiveness: [roll, pitch, yaw, thrust up] x actuator i
    /// (PX4's effectiveness times its allocation scale).
    e: [[f64; 4]; 4],
}

impl Allocation {
    /// As ControlAllocationPseudoInverse builds and normalises it. Controls
    /// are c = [roll, pitch, yaw, thrust] with roll/pitch/yaw the normalised
    /// torque setpoint (PX4 vehicle_torque_setpoint) and thrust the
    /// normalised collective thrust POSITIVE UP in [0, 1] (i.e. -thrust_z of
    /// PX4's vehicle_thrust_setpoint). Refuses invalid rotors, a control PX4
    /// would drop (a row with no entry above 0.05), and an effectiveness
    /// that is rank-deficient for these four controls.
    pub fn px4(rotors: &[AllocationRotor; 4]) -> Result<Self, String> {
        let mut problems = Problems::default();
        for (i, r) in rotors.iter().enumerate() {
            r.validate(&format!("rotors[{i}]"), &mut problems);
        }
        if !problems.is_empty() {
            return Err(problems.to_string());
        }

        // Rows roll, pitch, yaw, thrust z (down): moment = CT p x axis -
        // CT KM axis and thrust = CT axis, with axis (0, 0, -1).
        let mut b = Matrix4::<f64>::zeros();
        for (i, r) in rotors.iter().enumerate() {
            b[(0, i)] = -r.ct * r.py;
            b[(1, i)] = r.ct * r.px;
            b[(2, i)] = r.ct * r.km;
            b[(3, i)] = -r.ct;
        }
        for (row, name) in ["roll", "pitch", "yaw", "thrust"].into_iter().enumerate() {
            if (0..4).all(|i| b[(row, i)].abs() <= WEAK_ROW) {
                return Err(format!(
                    "no rotor's {name} effectiveness exceeds {WEAK_ROW} (CT times the lever arm, \
                     KM or 1), so PX4 drops the {name} control"
                ));
            }
        }
        let svd = b.svd(true, true);
        let (lo, hi) = (svd.singular_values.min(), svd.singular_values.max());
        // Finite: every entry was validated.
        if lo <= 1e-9 * hi {
            return Err(format!(
                "the rotors' effectiveness is rank-deficient for roll, pitch, yaw and thrust \
                 (singular values {lo:e} to {hi:e}): they cannot deliver the four controls \
                 independently"
            ));
        }
        let p = svd.pseudo_inverse(0.0)?;
        let col = |j: usize| [p[(0, j)], p[(1, j)], p[(2, j)], p[(3, j)]];

        // updateControlAllocationMatrixScale, with normalize_rpy as for
        // multirotors.
        let rp_scale = |c: [f64; 4]| {
            let n = c.iter().filter(|v| v.abs() > SMALL_MIX).count();
            if n > 0 {
                (c.iter().map(|v| v * v).sum::<f64>() / (n as f64 / 2.0)).sqrt()
            } else {
                1.0
            }
        };
        let s_rp = rp_scale(col(0)).max(rp_scale(col(1)));
        // col(2).max() runs over all 16 actuator slots, the 12 unused ones 0.
        let s_yaw = col(2).into_iter().fold(0.0, f64::max);
        let t = col(3);
        let n = t.iter().filter(|v| v.abs() > FLT_EPSILON).count();
        let s_t = if n > 0 {
            t.iter().map(|v| v.abs()).sum::<f64>() / n as f64
        } else {
            1.0
        };

        // normalizeControlAllocationMatrix: divide by the scales above
        // FLT_EPSILON, then zero the small entries. Thrust changes sign to
        // count up.
        let div = |s: f64| if s > FLT_EPSILON { s } else { 1.0 };
        let (d_rp, d_yaw, d_t) = (div(s_rp), div(s_yaw), div(s_t));
        let zeroed = |v: f64| if v.abs() < SMALL_MIX { 0.0 } else { v };
        let mut m = [[0.0; 4]; 4];
        for (i, row) in m.iter_mut().enumerate() {
            *row = [
                zeroed(p[(i, 0)] / d_rp),
                zeroed(p[(i, 1)] / d_rp),
                zeroed(p[(i, 2)] / d_yaw),
                zeroed(-p[(i, 3)] / d_t),
            ];
        }
        // getAllocatedControl: effectiveness times the scale (not the divisor).
        let mut e = [[0.0; 4]; 4];
        for i in 0..4 {
            e[0][i] = s_rp * b[(0, i)];
            e[1][i] = s_rp * b[(1, i)];
            e[2][i] = s_yaw * b[(2, i)];
            e[3][i] = -s_t * b[(3, i)];
        }
        Ok(Self { m, e })
    }

    /// The unclamped actuator setpoints u_i = M c (what the pseudo-inverse
    /// gives, before desaturation).
    #[inline(always)]
    pub fn unclamped<const L: usize>(&self, c: &[Lanes<L>; 4]) -> [Lanes<L>; 4] {
        let mut u = [Lanes::splat(0.0); 4];
        for (u, m) in u.iter_mut().zip(&self.m) {
            *u = c[0] * m[0] + c[1] * m[1] + c[2] * m[2] + c[3] * m[3];
        }
        u
    }

    /// PX4's multicopter default: sequential desaturation with airmode off
    /// (as ControlAllocationSequentialDesaturation's mixAirmodeDisabled and
    /// mixYaw do it), then clipped to [0, 1]: the actuator setpoints, lane by
    /// lane. A NaN lane comes out 0 (PX4 would pass the NaN on, which stops
    /// the motor).
    #[inline(always)]
    pub fn allocate<const L: usize>(&self, c: &[Lanes<L>; 4]) -> [Lanes<L>; 4] {
        let col = |j: usize| self.m.map(|row| row[j]);
        // PX4's thrust z column, negative: its setpoint is -thrust.
        let thrust_z = self.m.map(|row| -row[3]);
        let mut u = [Lanes::splat(0.0); 4];
        for (u, m) in u.iter_mut().zip(&self.m) {
            *u = c[0] * m[0] + c[1] * m[1] + c[3] * m[3];
        }
        desaturate(&mut u, &thrust_z, true, 1.0);
        desaturate(&mut u, &col(0), false, 1.0);
        desaturate(&mut u, &col(1), false, 1.0);
        for (u, m) in u.iter_mut().zip(&self.m) {
            *u += c[2] * m[2];
        }
        desaturate(&mut u, &col(2), false, 1.0 + MINIMUM_YAW_MARGIN);
        desaturate(&mut u, &thrust_z, true, 1.0);
        // ControlAllocator's clipActuatorSetpoint.
        for u in &mut u {
            *u = u.max(Lanes::splat(0.0)).min(Lanes::splat(1.0));
        }
        u
    }

    /// The controls that actuator setpoints u deliver in the same normalised
    /// units (the normalised effectiveness applied to u, as PX4's
    /// getAllocatedControl): equal to c when nothing saturates. Used for the
    /// loops' anti-windup.
    #[inline(always)]
    pub fn delivered<const L: usize>(&self, u: &[Lanes<L>; 4]) -> [Lanes<L>; 4] {
        let mut out = [Lanes::splat(0.0); 4];
        for (o, e) in out.iter_mut().zip(&self.e) {
            *o = u[0] * e[0] + u[1] * e[1] + u[2] * e[2] + u[3] * e[3];
        }
        out
    }

    /// The mixer matrix M (4 actuators x [roll, pitch, yaw, thrust]), for
    /// linearisation and tests.
    pub fn matrix(&self) -> [[f64; 4]; 4] {
        self.m
    }
}

/// desaturateActuators: add `gain d` to `u` for the gain that most reduces
/// the saturation (against [0, `max`]), then half the gain that remains;
/// with `increase_only` a lane whose first gain is negative is left alone.
#[inline(always)]
fn desaturate<const L: usize>(u: &mut [Lanes<L>; 4], d: &[f64; 4], increase_only: bool, max: f64) {
    let zero = Lanes::splat(0.0);
    let gain = desaturation_gain(u, d, max);
    let refused = if increase_only {
        gain.test(zero, |g, z| g < z)
    } else {
        [false; L]
    };
    let gain = Lanes::select(refused, zero, gain);
    for (u, &d) in u.iter_mut().zip(d) {
        *u += gain * d;
    }
    let gain = Lanes::select(refused, zero, desaturation_gain(u, d, max) * 0.5);
    for (u, &d) in u.iter_mut().zip(d) {
        *u += gain * d;
    }
}

/// computeDesaturationGain: `k_min + k_max` over the actuators with |d| >=
/// 0.2 of `k = (limit - u) / d` for those outside [0, `max`], both starting
/// at 0.
#[inline(always)]
fn desaturation_gain<const L: usize>(u: &[Lanes<L>; 4], d: &[f64; 4], max: f64) -> Lanes<L> {
    let zero = Lanes::splat(0.0);
    let (mut k_min, mut k_max) = (zero, zero);
    for (&u, &d) in u.iter().zip(d) {
        if d.abs() < WEAK_DESATURATION {
            continue;
        }
        // (0 - u) below 0, (max - u) above max, else 0, which moves neither
        // bound (a NaN lane also gives 0, as PX4's comparisons skip it).
        let k = ((zero - u).max(zero) + (Lanes::splat(max) - u).min(zero)) / d;
        k_min = k_min.min(k);
        k_max = k_max.max(k);
    }
    k_min + k_max
}

/// `controller.allocation`: the rotors PX4's allocator assumes, read with
/// the allocation they give, so that a scenario holding one has a working
/// mixer (rotors PX4 would refuse are refused on reading, naming why).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "[AllocationRotor; 4]", into = "[AllocationRotor; 4]")]
pub struct Px4Allocation {
    rotors: [AllocationRotor; 4],
    allocation: Allocation,
}

impl Px4Allocation {
    /// The allocation of `rotors` ([`Allocation::px4`]).
    pub fn new(rotors: [AllocationRotor; 4]) -> Result<Self, String> {
        Ok(Self {
            rotors,
            allocation: Allocation::px4(&rotors)?,
        })
    }

    /// The rotors, as PX4's CA_ROTORn parameters.
    pub fn rotors(&self) -> &[AllocationRotor; 4] {
        &self.rotors
    }

    /// The allocation they give.
    pub fn allocation(&self) -> &Allocation {
        &self.allocation
    }
}

impl TryFrom<[AllocationRotor; 4]> for Px4Allocation {
    type Error = String;
    fn try_from(rotors: [AllocationRotor; 4]) -> Result<Self, String> {
        Self::new(rotors)
    }
}

impl From<Px4Allocation> for [AllocationRotor; 4] {
    fn from(a: Px4Allocation) -> Self {
        a.rotors
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    fn one(c: [f64; 4]) -> [Lanes<1>; 4] {
        c.map(|v| Lanes([v]))
    }

    fn allocate(a: &Allocation, c: [f64; 4]) -> [f64; 4] {
        a.allocate(&one(c)).map(|u| u.0[0])
    }

    fn assert_close(got: [f64; 4], want: [f64; 4], tol: f64) {
        for i in 0..4 {
            assert!(
                (got[i] - want[i]).abs() <= tol,
                "entry {i}: {got:?} vs {want:?}"
            );
        }
    }

    /// A symmetric X in PX4's quad-X order: front right and rear left
    /// counter-clockwise, front left and rear right clockwise.
    fn symmetric_x() -> Allocation {
        let r = |px: f64, py: f64, km: f64| AllocationRotor {
            px,
            py,
            km,
            ct: 6.5,
        };
        Allocation::px4(&[
            r(0.2, 0.2, 0.05),
            r(-0.2, -0.2, 0.05),
            r(0.2, -0.2, -0.05),
            r(-0.2, 0.2, -0.05),
        ])
        .unwrap()
    }

    #[test]
    fn the_x500_mixer_matches_numpy() {
        // numpy 2 (float64), once: B from computeEffectivenessMatrix (6 rows,
        // CT 6.5), rows with no |entry| > 0.05 zeroed, np.linalg.pinv(B), then
        // updateControlAllocationMatrixScale and normalizeControlAllocationMatrix
        // transcribed from the C++ (normalize_rpy), thrust column negated.
        let want = [
            [
                -0.43773276930595717,
                0.7071067811865471,
                0.9090909090909092,
                0.9999999999999994,
            ],
            [
                0.43773276930595756,
                -0.7071067811865475,
                1.0,
                1.000000000000001,
            ],
            [
                0.43773276930595745,
                0.7071067811865478,
                -0.9090909090909087,
                0.9999999999999991,
            ],
            [
                -0.4377327693059577,
                -0.7071067811865477,
                -1.0000000000000002,
                1.0000000000000004,
            ],
        ];
        let m = Allocation::px4(&AllocationRotor::GZ_X500).unwrap().matrix();
        for i in 0..4 {
            assert_close(m[i], want[i], 1e-12);
        }
    }

    #[test]
    fn a_symmetric_x_mixes_as_px4s_signs_say() {
        // By hand: the pseudo-inverse's columns are +-1/(4 CT a) (roll,
        // pitch), +-1/(4 CT KM) (yaw) and -1/(4 CT) (thrust z); normalised,
        // roll and pitch entries are +-1/sqrt(2), yaw +-1, thrust 1.
        let a = symmetric_x();
        let h = std::f64::consts::FRAC_1_SQRT_2;
        for t in [0.0, 0.3, 0.6, 1.0] {
            assert_close(allocate(&a, [0.0, 0.0, 0.0, t]), [t; 4], 1e-12);
        }
        // +roll (right side down) raises the left rotors (py < 0: 1 and 2).
        let r = 0.2;
        let u = a.unclamped(&one([r, 0.0, 0.0, 0.5])).map(|u| u.0[0]);
        assert_close(
            u,
            [0.5 - h * r, 0.5 + h * r, 0.5 + h * r, 0.5 - h * r],
            1e-12,
        );
        // +pitch (nose up) raises the front rotors (0 and 2).
        let u = a.unclamped(&one([0.0, r, 0.0, 0.5])).map(|u| u.0[0]);
        assert_close(
            u,
            [0.5 + h * r, 0.5 - h * r, 0.5 + h * r, 0.5 - h * r],
            1e-12,
        );
        // +yaw (nose right) raises the KM > 0 (counter-clockwise) rotors.
        let u = a.unclamped(&one([0.0, 0.0, r, 0.5])).map(|u| u.0[0]);
        assert_close(u, [0.5 + r, 0.5 + r, 0.5 - r, 0.5 - r], 1e-12);
    }

    #[test]
    fn delivered_undoes_unclamped() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
        for a in [
            symmetric_x(),
            Allocation::px4(&AllocationRotor::GZ_X500).unwrap(),
        ] {
            for _ in 0..200 {
                let c = [
                    rng.random_range(-1.0..=1.0),
                    rng.random_range(-1.0..=1.0),
                    rng.random_range(-1.0..=1.0),
                    rng.random_range(0.0..=1.0),
                ];
                let back = a.delivered(&a.unclamped(&one(c))).map(|d| d.0[0]);
                assert_close(back, c, 1e-12);
            }
        }
    }

    #[test]
    fn saturation_at_the_top_lowers_the_thrust_and_keeps_the_roll() {
        // By hand from mixAirmodeDisabled: u = 0.9 -+ 0.2 (right, left); the
        // thrust step finds k = (1 - 1.1) / -1 = 0.1 > 0 and lowers all four
        // by 0.1; nothing else saturates.
        let a = symmetric_x();
        let r = 0.2 * std::f64::consts::SQRT_2;
        assert_close(
            allocate(&a, [r, 0.0, 0.0, 0.9]),
            [0.6, 1.0, 1.0, 0.6],
            1e-12,
        );
    }

    #[test]
    fn saturation_at_the_bottom_gives_up_roll_not_thrust() {
        // By hand: u = 0.1 -+ 0.2; the thrust gain (0 + 0.1) / -1 < 0 is
        // refused (airmode off); the roll step k = 0.1 / -(1/sqrt 2) scales
        // the roll by half: left 0.2, right 0.
        let a = symmetric_x();
        let r = 0.2 * std::f64::consts::SQRT_2;
        assert_close(
            allocate(&a, [r, 0.0, 0.0, 0.1]),
            [0.0, 0.2, 0.2, 0.0],
            1e-12,
        );
    }

    #[test]
    fn the_half_step_may_raise_the_thrust_back() {
        // By hand: u = 0.7 -+ 0.6 = (0.1, 1.3). Thrust: k = 0.3 gives
        // (-0.2, 1.0); its half step 0.5 * (0.2 / -1) on the -1 column raises
        // all by 0.1: (-0.1, 1.1). Roll: k = -0.1 sqrt 2 from both ends,
        // giving (0, 1). Without the half step it would be (0, 0.8).
        let a = symmetric_x();
        let r = 0.6 * std::f64::consts::SQRT_2;
        assert_close(
            allocate(&a, [r, 0.0, 0.0, 0.7]),
            [0.0, 1.0, 1.0, 0.0],
            1e-12,
        );
    }

    #[test]
    fn yaw_at_high_thrust_is_cut_to_the_margin_then_thrust_lowered() {
        // By hand from mixYaw: u = 0.95 +- 0.3 = (1.25, 0.65); yaw against
        // max 1.15: k = -0.1, giving (1.15, 0.75); thrust: k = 0.15, giving
        // (1, 0.6).
        let a = symmetric_x();
        assert_close(
            allocate(&a, [0.0, 0.0, 0.3, 0.95]),
            [1.0, 1.0, 0.6, 0.6],
            1e-12,
        );
    }

    #[test]
    fn the_x500_desaturates_as_a_python_port_does() {
        // numpy, once: the mixer of the_x500_mixer_matches_numpy and a line
        // by line Python port of mixAirmodeDisabled, mixYaw,
        // desaturateActuators and computeDesaturationGain, then np.clip.
        let a = Allocation::px4(&AllocationRotor::GZ_X500).unwrap();
        let cases = [
            (
                [0.5, -0.3, 0.2, 0.8],
                [
                    0.12436679834574985,
                    1.0,
                    0.2893722949244343,
                    0.2622672306940421,
                ],
            ),
            (
                [-0.9, 0.6, -0.5, 0.15],
                [0.29999999999999993, 0.0, 0.3, 1.1102230246251565e-16],
            ),
            (
                [0.3, 0.3, 0.9, 0.5],
                [
                    0.7231286897934934,
                    0.5757359312880721,
                    0.7011353789184344,
                    0.0,
                ],
            ),
        ];
        for (c, want) in cases {
            assert_close(allocate(&a, c), want, 1e-12);
        }
    }

    #[test]
    fn outputs_lie_in_the_unit_range_and_lanes_are_independent() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
        let a = Allocation::px4(&AllocationRotor::GZ_X500).unwrap();
        for _ in 0..100 {
            let c: [Lanes<8>; 4] =
                std::array::from_fn(|_| Lanes::from_fn(|_| rng.random_range(-3.0..=3.0)));
            let u = a.allocate(&c);
            for l in 0..8 {
                let alone = a.allocate(&c.map(|v| Lanes([v.0[l]])));
                for i in 0..4 {
                    assert!((0.0..=1.0).contains(&u[i].0[l]), "{:?}", u[i]);
                    assert_eq!(u[i].0[l].to_bits(), alone[i].0[0].to_bits());
                }
            }
        }
    }

    #[test]
    fn bad_rotors_are_refused_with_a_reason() {
        let at = |px, py, km, ct| AllocationRotor { px, py, km, ct };
        let same = [at(0.1, 0.1, 0.05, 6.5); 4];
        let same = Allocation::px4(&same).unwrap_err();
        assert!(same.contains("rank-deficient"), "{same}");

        let mut rotors = AllocationRotor::GZ_X500;
        rotors[2].ct = 0.0;
        let e = Allocation::px4(&rotors).unwrap_err();
        assert!(e.contains("rotors[2].ct") && e.contains("> 0"), "{e}");

        let mut rotors = AllocationRotor::GZ_X500;
        rotors[1].px = f64::NAN;
        let e = Allocation::px4(&rotors).unwrap_err();
        assert!(e.contains("rotors[1].px") && e.contains("finite"), "{e}");

        // CT 1 with KM +-0.05: every yaw entry is 0.05, which PX4 drops.
        let yawless = AllocationRotor::GZ_X500.map(|r| AllocationRotor { ct: 1.0, ..r });
        let e = Allocation::px4(&yawless).unwrap_err();
        assert!(e.contains("drops the yaw"), "{e}");

        let json = r#"{"px": 0.13, "py": 0.22, "km": 0.05}"#;
        let r: AllocationRotor = serde_json::from_str(json).unwrap();
        assert_eq!(r, AllocationRotor::GZ_X500[0]);
        assert!(
            serde_json::from_str::<AllocationRotor>(r#"{"px":0,"py":0,"km":0,"kt":1}"#).is_err()
        );
    }
}
