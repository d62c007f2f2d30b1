//! The model linearised at hover: the plant's A, B, C (by central differences
//! of the nonlinear equations of motion through the mixer), each axis's
//! open-loop frequency response P(jw) from its loop output to its measured
//! output, and the closed loops with the four PIDs, in continuous time
//! (integrator and derivative-filter states) and sampled at `control_hz` with
//! the zero-order hold and the discretisation the rollout uses.

use nalgebra::{Complex, DMatrix, DVector, SMatrix};

use crate::Axis;
use crate::controller::Gains;
use crate::dynamics::{External, Plant, STATE_LEN, State, idx};
use crate::mixer::Mixer;
use crate::pid::Derivative;
use crate::vehicle::Vehicle;

/// The plant at hover: x' = A x + B u, y = C x, with u the four loop outputs
/// (u_roll, u_pitch, u_yaw, u_alt, indexed by [`Axis::index`]) and y the four
/// measured outputs (phi, theta, psi, z).
#[derive(Debug, Clone, PartialEq)]
pub struct HoverModel {
    /// State matrix, 16 x 16.
    pub a: SMatrix<f64, STATE_LEN, STATE_LEN>,
    /// Input matrix, 16 x 4 (through the mixer, unclamped at hover).
    pub b: SMatrix<f64, STATE_LEN, 4>,
    /// Output matrix, 4 x 16.
    pub c: SMatrix<f64, 4, STATE_LEN>,
}

/// Number of closed-loop states: the plant's and two per PID (integral, filter).
pub const CLOSED_LOOP_LEN: usize = STATE_LEN + 8;

/// The closed-loop state a row or column of a closed-loop matrix stands for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClosedLoopState {
    /// A plant state, by [`idx`].
    Plant(usize),
    /// The integral of an axis's error.
    Integral(Axis),
    /// An axis's derivative-filter state.
    Filter(Axis),
    /// An axis's rate at the previous sample (the sampled cascade's
    /// backward difference).
    PreviousRate(Axis),
}

impl ClosedLoopState {
    /// The state at closed-loop index `i`: the plant's 16, then the four
    /// integrals, the four filter states and (sampled cascade only) the
    /// four previous rates, each in axis order.
    pub fn at(i: usize) -> ClosedLoopState {
        match i {
            i if i < STATE_LEN => ClosedLoopState::Plant(i),
            i if i < STATE_LEN + 4 => ClosedLoopState::Integral(Axis::ALL[i - STATE_LEN]),
            i if i < STATE_LEN + 8 => ClosedLoopState::Filter(Axis::ALL[i - STATE_LEN - 4]),
            i => ClosedLoopState::PreviousRate(Axis::ALL[(i - STATE_LEN - 8) % 4]),
        }
    }
}

fn integral_index(axis: Axis) -> usize {
    STATE_LEN + axis.index()
}

fn filter_index(axis: Axis) -> usize {
    STATE_LEN + 4 + axis.index()
}

fn previous_rate_index(axis: Axis) -> usize {
    STATE_LEN + 8 + axis.index()
}

impl HoverModel {
    /// Linearises `plant` flown by a controller built on `nominal` about hover
    /// at the nominal command (the rotors at the nominal Omega_0).
    ///
    /// Central differences with steps scaled to each variable; the equations
    /// are smooth at hover (no clamp is active there), so the truncation error
    /// is O(h^2) ~ 1e-12 relative.
    pub fn at_hover(plant: &Vehicle, nominal: &Vehicle) -> HoverModel {
        Self::through(plant, nominal, &Mixer::new(nominal))
    }

    /// As [`HoverModel::at_hover`] through `mixer` (the one the controller
    /// flies, [`Mixer::of`]): on PX4's allocation the inputs are its
    /// normalised controls about the hover thrust.
    pub fn through(plant: &Vehicle, nominal: &Vehicle, mixer: &Mixer) -> HoverModel {
        let dynamics = Plant::new(plant);
        let omega0 = nominal.hover_omega_rad_s();
        let hover_thrust = mixer.hover_command();
        let x0: State = Plant::hover_state(omega0);
        let f = |x: &State, u: &[f64; 4]| {
            let commanded = [
                hover_thrust + u[Axis::Altitude.index()],
                u[Axis::Roll.index()],
                u[Axis::Pitch.index()],
                u[Axis::Yaw.index()],
            ];
            let omega_cmd = mixer.mix(&commanded).omega_cmd;
            dynamics.derivative(x, &omega_cmd, &External::default())
        };
        let u0 = [0.0; 4];

        let mut a = SMatrix::<f64, STATE_LEN, STATE_LEN>::zeros();
        for j in 0..STATE_LEN {
            let h = 1e-5 * x0[j].abs().max(1.0);
            let (mut xp, mut xm) = (x0, x0);
            xp[j] += h;
            xm[j] -= h;
            let (dp, dm) = (f(&xp, &u0), f(&xm, &u0));
            for i in 0..STATE_LEN {
                a[(i, j)] = (dp[i] - dm[i]) / (2.0 * h);
            }
        }
        let mut b = SMatrix::<f64, STATE_LEN, 4>::zeros();
        for axis in Axis::ALL {
            let j = axis.index();
            let h = 1e-5 * hover_thrust;
            let (mut up, mut um) = (u0, u0);
            up[j] += h;
            um[j] -= h;
            let (dp, dm) = (f(&x0, &up), f(&x0, &um));
            for i in 0..STATE_LEN {
                b[(i, j)] = (dp[i] - dm[i]) / (2.0 * h);
            }
        }
        let mut c = SMatrix::<f64, 4, STATE_LEN>::zeros();
        for axis in Axis::ALL {
            c[(axis.index(), axis.state_index())] = 1.0;
        }
        HoverModel { a, b, c }
    }

    /// P(jw) of every axis, `[P_roll, P_pitch, P_yaw, P_alt]`: the response
    /// of each measured output to its own loop output, from a complex solve of
    /// (jw I - A) x = b on the full 16 states (see [`HoverModel::axis_plant`]
    /// for the cheap equivalent).
    pub fn plant_response(&self, w: f64) -> [Complex<f64>; 4] {
        Axis::ALL.map(|axis| {
            let j = axis.index();
            AxisPlant {
                a: DMatrix::from_fn(STATE_LEN, STATE_LEN, |r, k| self.a[(r, k)]),
                b: DVector::from_fn(STATE_LEN, |r, _| self.b[(r, j)]),
                c: DVector::from_fn(STATE_LEN, |r, _| self.c[(j, r)]),
            }
            .response(w)
        })
    }

    /// The minimal-order part of the plant between `axis`'s loop output and
    /// its measured output: the states reachable from the input and reaching
    /// the output through the nonzero pattern of A. Dropping the others leaves
    /// c (sI - A)^-1 b unchanged, and makes each evaluation a tiny solve.
    pub fn axis_plant(&self, axis: Axis) -> AxisPlant {
        let j = axis.index();
        let n = STATE_LEN;
        let mut reached: Vec<bool> = (0..n).map(|i| self.b[(i, j)] != 0.0).collect();
        let mut reaching: Vec<bool> = (0..n).map(|i| self.c[(j, i)] != 0.0).collect();
        loop {
            let mut grew = false;
            for r in 0..n {
                for k in 0..n {
                    if self.a[(r, k)] != 0.0 {
                        if reached[k] && !reached[r] {
                            reached[r] = true;
                            grew = true;
                        }
                        if reaching[r] && !reaching[k] {
                            reaching[k] = true;
                            grew = true;
                        }
                    }
                }
            }
            if !grew {
                break;
            }
        }
        let keep: Vec<usize> = (0..n).filter(|&i| reached[i] && reaching[i]).collect();
        AxisPlant {
            a: DMatrix::from_fn(keep.len(), keep.len(), |r, k| self.a[(keep[r], keep[k])]),
            b: DVector::from_fn(keep.len(), |r, _| self.b[(keep[r], j)]),
            c: DVector::from_fn(keep.len(), |r, _| self.c[(j, keep[r])]),
        }
    }

    /// The continuous-time closed loop with the four PIDs (reference zero):
    /// integral' = -y, f' = N (-y - f), u = -Kp y + Ki integral + Kd N (-y - f).
    pub fn closed_loop(&self, gains: &Gains) -> DMatrix<f64> {
        let n = CLOSED_LOOP_LEN;
        let mut m = DMatrix::zeros(n, n);
        m.view_mut((0, 0), (STATE_LEN, STATE_LEN))
            .copy_from(&self.a);
        for axis in Axis::ALL {
            let g = gains.axis(axis);
            let (j, out) = (axis.index(), axis.state_index());
            let (xi, f) = (integral_index(axis), filter_index(axis));
            // u as a row over the closed-loop state.
            let mut u = DVector::zeros(n);
            u[xi] = g.ki;
            if g.derivative == Derivative::MeasuredRate {
                // u = -Kp y + Ki integral - Kd y'; the filter state is idle.
                u[out] = -g.kp;
                u[axis.rate_state_index()] = -g.kd;
            } else {
                u[out] = -g.kp - g.kd * g.n;
                u[f] = -g.kd * g.n;
            }
            for i in 0..STATE_LEN {
                let bij = self.b[(i, j)];
                if bij != 0.0 {
                    for k in 0..n {
                        m[(i, k)] += bij * u[k];
                    }
                }
            }
            m[(xi, out)] = -1.0;
            m[(f, out)] = -g.n;
            m[(f, f)] = -g.n;
        }
        m
    }

    /// The closed loop sampled every `ts` seconds: the plant under zero-order
    /// hold, the PIDs as the rollout runs them (forward-Euler integral,
    /// backward-Euler filter), the controller reading the state with no delay.
    /// The state is (x_k, integral_k, f_{k-1}).
    pub fn sampled_closed_loop(&self, gains: &Gains, ts: f64) -> DMatrix<f64> {
        let (phi, gamma) = self.zero_order_hold(ts);
        let n = CLOSED_LOOP_LEN;
        // Rows: u_k and f_k as linear maps of the sampled state.
        let mut u = DMatrix::zeros(4, n);
        let mut f_next = DMatrix::zeros(4, n);
        for axis in Axis::ALL {
            let g = gains.axis(axis);
            let (j, out) = (axis.index(), axis.state_index());
            let (xi, f) = (integral_index(axis), filter_index(axis));
            let d = g.n / (1.0 + g.n * ts); // D_k = d (-y_k - f_{k-1})
            u[(j, xi)] = g.ki;
            if g.derivative == Derivative::MeasuredRate {
                u[(j, out)] = -g.kp;
                u[(j, axis.rate_state_index())] = -g.kd;
            } else {
                u[(j, out)] = -g.kp - g.kd * d;
                u[(j, f)] = -g.kd * d;
            }
            f_next[(j, out)] = -ts * d;
            f_next[(j, f)] = 1.0 - ts * d;
        }
        let mut m = DMatrix::zeros(n, n);
        m.view_mut((0, 0), (STATE_LEN, STATE_LEN)).copy_from(&phi);
        let gu = &gamma * &u;
        let mut top = m.view_mut((0, 0), (STATE_LEN, n));
        top += gu;
        for axis in Axis::ALL {
            let (j, out) = (axis.index(), axis.state_index());
            let (xi, f) = (integral_index(axis), filter_index(axis));
            m[(xi, xi)] = 1.0;
            m[(xi, out)] = -ts;
            for k in 0..n {
                m[(f, k)] = f_next[(j, k)];
            }
        }
        m
    }

    /// The continuous closed loop under the cascade `gains` (reference zero,
    /// no rate limit), outputs scaled by `unit` (the authority), in the PID
    /// loop's layout ([`CLOSED_LOOP_LEN`]): the plant, the four integrators
    /// I (output units), the four derivative filters z. With w the rate
    /// state and `w' = A_w x + B_w u`,
    /// `u = unit (-K P (P_out y + w) + I - K D w'_f - FF P_out y)`,
    /// `I' = K i (-P_out y - w)` and `z' = wc (w' - z)`, `w'_f = z`; with a
    /// filter off, `w'_f = w'` itself and u is solved for (its filter state
    /// idles at -1, feeding nothing).
    pub fn cascade_closed_loop(
        &self,
        gains: &crate::CascadeGains,
        unit: &[f64; 4],
    ) -> DMatrix<f64> {
        let n = CLOSED_LOOP_LEN;
        // u = r x_cl + q w', w' = A_w x + B_w u: rows r and diagonal q.
        let mut r = DMatrix::zeros(4, n);
        let mut q = DMatrix::zeros(4, 4);
        let mut aw = DMatrix::zeros(4, n);
        let mut bw = DMatrix::zeros(4, 4);
        for axis in Axis::ALL {
            let g = gains.axis(axis);
            let (j, out, rate) = (axis.index(), axis.state_index(), axis.rate_state_index());
            let a = unit[j];
            r[(j, out)] = -a * (g.k * g.p + g.ff) * g.outer_p;
            r[(j, rate)] = -a * g.k * g.p;
            if g.i > 0.0 {
                // An integrator without gain stays at 0: it feeds nothing.
                r[(j, integral_index(axis))] = a;
            }
            if g.d_cutoff_hz > 0.0 {
                r[(j, filter_index(axis))] = -a * g.k * g.d;
            } else {
                q[(j, j)] = -a * g.k * g.d;
            }
            for k in 0..STATE_LEN {
                aw[(j, k)] = self.a[(rate, k)];
            }
            for i in 0..4 {
                bw[(j, i)] = self.b[(rate, i)];
            }
        }
        // (1 - q B_w) u = (r + q A_w) x_cl.
        let lhs = DMatrix::identity(4, 4) - &q * &bw;
        let u = lhs
            .lu()
            .solve(&(&r + &q * &aw))
            .unwrap_or_else(|| DMatrix::from_element(4, n, f64::NAN));
        let w_dot = &aw + &bw * &u;
        let mut m = DMatrix::zeros(n, n);
        m.view_mut((0, 0), (STATE_LEN, STATE_LEN))
            .copy_from(&self.a);
        let bu = self.b * &u;
        let mut top = m.view_mut((0, 0), (STATE_LEN, n));
        top += bu;
        for axis in Axis::ALL {
            let g = gains.axis(axis);
            let (j, out, rate) = (axis.index(), axis.state_index(), axis.rate_state_index());
            let (xi, f) = (integral_index(axis), filter_index(axis));
            m[(xi, out)] = -g.k * g.i * g.outer_p;
            m[(xi, rate)] = -g.k * g.i;
            if g.d_cutoff_hz > 0.0 {
                let wc = 2.0 * std::f64::consts::PI * g.d_cutoff_hz;
                for k in 0..n {
                    m[(f, k)] = wc * w_dot[(j, k)];
                }
                m[(f, f)] -= wc;
            } else {
                m[(f, f)] = -1.0;
            }
        }
        m
    }

    /// The closed loop under the cascade `gains` sampled every `ts` seconds,
    /// as the rollout flies it (`docs/cascade.md`): the plant under
    /// zero-order hold, outputs scaled by `unit` (the authority), the rate
    /// and the outputs read from the state with no delay. The state is
    /// (x_k, the four I_k, the four z_{k-1}, the four w_{k-1}): the
    /// integrators, the filtered rate derivatives and the previous rates
    /// ([`ClosedLoopState::at`]), with
    /// `z_k = (1 - alpha) z_{k-1} + alpha (w_k - w_{k-1}) / ts` and
    /// `I_{k+1} = I_k + K i e_w ts` (no rate limit, no clamp: linear).
    pub fn sampled_cascade_closed_loop(
        &self,
        gains: &crate::CascadeGains,
        unit: &[f64; 4],
        ts: f64,
    ) -> DMatrix<f64> {
        let (phi, gamma) = self.zero_order_hold(ts);
        let n = CLOSED_LOOP_LEN + 4;
        let mut u = DMatrix::zeros(4, n);
        let mut next = DMatrix::zeros(n, n);
        for axis in Axis::ALL {
            let g = gains.axis(axis);
            let (j, out, rate) = (axis.index(), axis.state_index(), axis.rate_state_index());
            let (i_at, z_at, w_at) = (
                integral_index(axis),
                filter_index(axis),
                previous_rate_index(axis),
            );
            let alpha = g.derivative_alpha(ts);
            // z_k as a row over the sampled state.
            let mut z = DVector::zeros(n);
            z[z_at] = 1.0 - alpha;
            z[rate] += alpha / ts;
            z[w_at] -= alpha / ts;
            // e_w = -P_out y - w; u = A (K P e_w + I - K D z_k - FF P_out y).
            let a = unit[j];
            u[(j, out)] = -a * (g.k * g.p + g.ff) * g.outer_p;
            u[(j, rate)] = -a * g.k * g.p;
            if g.i > 0.0 {
                // An integrator without gain stays at 0: it feeds nothing.
                u[(j, i_at)] = a;
            }
            for k in 0..n {
                u[(j, k)] -= a * g.k * g.d * z[k];
            }
            next[(i_at, i_at)] = 1.0;
            next[(i_at, out)] = -g.k * g.i * g.outer_p * ts;
            next[(i_at, rate)] = -g.k * g.i * ts;
            for k in 0..n {
                next[(z_at, k)] = z[k];
            }
            next[(w_at, rate)] = 1.0;
        }
        let top = &gamma * &u;
        for r in 0..STATE_LEN {
            for k in 0..n {
                next[(r, k)] = top[(r, k)] + if k < STATE_LEN { phi[(r, k)] } else { 0.0 };
            }
        }
        next
    }

    /// Phi = exp(A ts) and Gamma = int_0^ts exp(A s) ds B, from the matrix
    /// exponential of [[A, B], [0, 0]] ts.
    pub fn zero_order_hold(&self, ts: f64) -> (DMatrix<f64>, DMatrix<f64>) {
        let n = STATE_LEN;
        let mut aug = DMatrix::zeros(n + 4, n + 4);
        aug.view_mut((0, 0), (n, n)).copy_from(&(self.a * ts));
        aug.view_mut((0, n), (n, 4)).copy_from(&(self.b * ts));
        let e = aug.exp();
        (
            e.view((0, 0), (n, n)).into_owned(),
            e.view((0, n), (n, 4)).into_owned(),
        )
    }
}

/// One axis's plant P(s) = c^T (sI - A)^-1 b in a minimal-order realisation.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisPlant {
    /// State matrix.
    pub a: DMatrix<f64>,
    /// Input vector.
    pub b: DVector<f64>,
    /// Output vector.
    pub c: DVector<f64>,
}

impl AxisPlant {
    /// The continuous closed loop of this plant with the cascaded loop `g`
    /// (`docs/cascade.md`), its output unit `unit` (reference zero, no rate
    /// limit): the plant's states, then the integrator I if `g.i > 0`, then
    /// the derivative filter's state if it is on. With w = c A x the rate
    /// and w' = c A^2 x + c A b u its derivative,
    /// `u = unit (-K P (P_out y + w) + I - K D w'_f - FF P_out y)`,
    /// `I' = K i (-P_out y - w)`, `z' = wc (w' - z)` with `w'_f = z`
    /// (filtered) or `w'` itself (solved for u, when the filter is off).
    pub fn cascade_closed_loop(&self, g: &crate::CascadeLoopGains, unit: f64) -> DMatrix<f64> {
        let n = self.a.nrows();
        let ca = self.c.transpose() * &self.a;
        let ca2 = &ca * &self.a;
        let cab = (&ca * &self.b)[(0, 0)];
        let with_i = g.i > 0.0;
        let filtered = g.d_cutoff_hz > 0.0;
        let (xi, xz) = (n, n + usize::from(with_i));
        let size = n + usize::from(with_i) + usize::from(filtered);
        let wc = 2.0 * std::f64::consts::PI * g.d_cutoff_hz;
        // u as a row over the closed-loop state: u = row . state.
        let mut row = DVector::zeros(size);
        for k in 0..n {
            row[k] = -unit
                * (g.k * g.p * (g.outer_p * self.c[k] + ca[k]) + g.ff * g.outer_p * self.c[k]);
        }
        if with_i {
            row[xi] = unit;
        }
        if filtered {
            row[xz] = -unit * g.k * g.d;
        } else {
            // w' = c A^2 x + c A b u: u (1 + unit K D c A b) = ... - unit K D c A^2 x.
            for k in 0..n {
                row[k] -= unit * g.k * g.d * ca2[k];
            }
            let scale = 1.0 / (1.0 + unit * g.k * g.d * cab);
            row *= scale;
        }
        let mut m = DMatrix::zeros(size, size);
        m.view_mut((0, 0), (n, n)).copy_from(&self.a);
        for i in 0..n {
            for k in 0..size {
                m[(i, k)] += self.b[i] * row[k];
            }
        }
        if with_i {
            for k in 0..n {
                m[(xi, k)] = -g.k * g.i * (g.outer_p * self.c[k] + ca[k]);
            }
        }
        if filtered {
            // z' = wc (c A^2 x + c A b u - z).
            for k in 0..size {
                m[(xz, k)] = wc * cab * row[k];
            }
            for k in 0..n {
                m[(xz, k)] += wc * ca2[k];
            }
            m[(xz, xz)] -= wc;
        }
        m
    }

    /// The continuous closed loop of this plant with the PID `g` (reference
    /// zero): the plant's states, then the integral and the filter state.
    pub fn closed_loop(&self, g: &crate::PidGains) -> DMatrix<f64> {
        let n = self.a.nrows();
        let mut m = DMatrix::zeros(n + 2, n + 2);
        m.view_mut((0, 0), (n, n)).copy_from(&self.a);
        if g.derivative == Derivative::MeasuredRate {
            // y' = c A x + c b u, so u = -Kp y + Ki xi - Kd y' solves to
            // u = (-(Kp c + Kd c A) x + Ki xi) / (1 + Kd c b); the filter
            // state is idle (a stable mode at -N that feeds nothing, as in
            // the full model).
            let ca = self.c.transpose() * &self.a;
            let scale = 1.0 / (1.0 + g.kd * self.c.dot(&self.b));
            for i in 0..n {
                for k in 0..n {
                    m[(i, k)] -= self.b[i] * scale * (g.kp * self.c[k] + g.kd * ca[k]);
                }
                m[(i, n)] = self.b[i] * scale * g.ki;
            }
            for k in 0..n {
                m[(n, k)] = -self.c[k];
            }
            m[(n + 1, n + 1)] = -g.n;
            return m;
        }
        // y = c x; u = -(Kp + Kd N) y + Ki xi - Kd N f.
        for i in 0..n {
            for k in 0..n {
                m[(i, k)] -= self.b[i] * (g.kp + g.kd * g.n) * self.c[k];
            }
            m[(i, n)] = self.b[i] * g.ki;
            m[(i, n + 1)] = -self.b[i] * g.kd * g.n;
        }
        for k in 0..n {
            m[(n, k)] = -self.c[k];
            m[(n + 1, k)] = -g.n * self.c[k];
        }
        m[(n + 1, n + 1)] = -g.n;
        m
    }

    /// P(jw).
    pub fn response(&self, w: f64) -> Complex<f64> {
        let n = self.a.nrows();
        let m = DMatrix::from_fn(n, n, |i, j| {
            let diag = if i == j {
                Complex::new(0.0, w)
            } else {
                Complex::new(0.0, 0.0)
            };
            diag - Complex::new(self.a[(i, j)], 0.0)
        });
        let rhs = DVector::from_fn(n, |i, _| Complex::new(self.b[i], 0.0));
        match m.lu().solve(&rhs) {
            Some(x) => (0..n).fold(Complex::new(0.0, 0.0), |acc, i| acc + x[i] * self.c[i]),
            None => Complex::new(f64::NAN, f64::NAN),
        }
    }
}

/// Closed-loop indices of the states that feed nothing back: x, vx, y, vy
/// (position is not controlled by the four loops).
pub const UNCONTROLLED: [usize; 4] = [idx::X, idx::VX, idx::Y, idx::VY];

/// Eigenvalues of a real square matrix, or `None` if the QR iteration does
/// not converge. The matrix is balanced first (Parlett and Reinsch's diagonal
/// scaling by powers of 2, a similarity: eigenvalues unchanged, rounding
/// exact), which the loops' mix of 1e-5 and 1e5 entries needs for the
/// iteration to converge. nalgebra's iteration has no exceptional shifts and
/// can stall where eigenvalues repeat (the three motor modes that a roll or
/// pitch loop does not move); the transpose, and the unbalanced matrix and
/// its transpose, have the same eigenvalues and take other paths, so each is
/// tried in turn; then the balanced matrix with its rows and columns in
/// reverse order (a permutation similarity), and shifted by sigma I (whose
/// eigenvalues are lambda + sigma: the iteration starts elsewhere, and a
/// sampled loop's delay line, a chain of zero eigenvalues, stalls it less),
/// before the answer is `None`. The iteration count is bounded, so a bad
/// matrix is an answer, never a hang.
pub fn eigenvalues(m: &DMatrix<f64>) -> Option<Vec<Complex<f64>>> {
    if m.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let n = m.nrows().max(1);
    let mut balanced = m.clone();
    balance(&mut balanced);
    let scale = balanced.iter().fold(0.0f64, |a, v| a.max(v.abs())).max(1.0);
    (0..8).find_map(|attempt| {
        let (a, shift) = match attempt {
            0 => (balanced.clone(), 0.0),
            1 => (balanced.transpose(), 0.0),
            2 => (m.clone(), 0.0),
            3 => (m.transpose(), 0.0),
            4 => (
                DMatrix::from_fn(n, n, |i, j| balanced[(n - 1 - i, n - 1 - j)]),
                0.0,
            ),
            5 => (balanced.clone(), 0.37 * scale),
            6 => (balanced.transpose(), -0.61 * scale),
            _ => (
                DMatrix::from_fn(n, n, |i, j| balanced[(n - 1 - i, n - 1 - j)]),
                0.23 * scale,
            ),
        };
        let shifted = if shift == 0.0 {
            a
        } else {
            a + DMatrix::identity(n, n) * shift
        };
        nalgebra::linalg::Schur::try_new(shifted, f64::EPSILON, 1000 * n).map(|s| {
            s.complex_eigenvalues()
                .iter()
                .map(|z| z - Complex::new(shift, 0.0))
                .collect()
        })
    })
}

/// The spectral radius of a real square matrix: the largest |lambda| of
/// [`eigenvalues`] or, where the QR iteration does not converge, Gelfand's
/// `lim ||A^k||^(1/k)` by 60 squarings (k = 2^60), each renormalised so
/// that nothing overflows: a Jordan block's polynomial growth, k^(n-1),
/// is gone from its k-th root, and the answer is within a few ulps of
/// rho for any matrix the loops make. `None` for a non-finite matrix.
pub fn spectral_radius(m: &DMatrix<f64>) -> Option<f64> {
    if let Some(ls) = eigenvalues(m) {
        return Some(ls.iter().map(|z| z.norm()).fold(0.0, f64::max));
    }
    gelfand_radius(m)
}

/// [`spectral_radius`]'s fallback, on its own for its tests.
fn gelfand_radius(m: &DMatrix<f64>) -> Option<f64> {
    if m.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let mut b = m.clone();
    balance(&mut b);
    let norm = b.norm();
    if norm == 0.0 {
        return Some(0.0);
    }
    b /= norm;
    let mut log_norm = norm.ln();
    let mut k = 1.0f64;
    for _ in 0..60 {
        b = &b * &b;
        let s = b.norm();
        if s == 0.0 || !s.is_finite() {
            return (s == 0.0).then_some(0.0);
        }
        b /= s;
        log_norm = 2.0 * log_norm + s.ln();
        k *= 2.0;
    }
    Some((log_norm / k).exp())
}

/// Returns the sweeps it took (at most 100).
fn balance(a: &mut DMatrix<f64>) -> usize {
    const RADIX: f64 = 2.0;
    let n = a.nrows();
    for sweep in 1..=100 {
        let mut done = true;
        for i in 0..n {
            let mut c: f64 = (0..n).filter(|&j| j != i).map(|j| a[(j, i)].abs()).sum();
            let r: f64 = (0..n).filter(|&j| j != i).map(|j| a[(i, j)].abs()).sum();
            if c == 0.0 || r == 0.0 {
                continue;
            }
            let s = c + r;
            let mut f = 1.0;
            let mut g = r / RADIX;
            while c < g {
                f *= RADIX;
                c *= RADIX * RADIX;
            }
            g = r * RADIX;
            while c > g {
                f /= RADIX;
                c /= RADIX * RADIX;
            }
            // c is now the column norm times f^2, so (c + r)/f is the row
            // and column norms after the scaling; it is worth it only if
            // they shrink by 5 %, the test that ends the sweeps.
            if (c + r) / f < 0.95 * s {
                done = false;
                for j in 0..n {
                    a[(i, j)] /= f;
                    a[(j, i)] *= f;
                }
            }
        }
        if done {
            return sweep;
        }
    }
    100
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Gelfand's formula against known spectra: a 6x6 Jordan block at
    /// 0.99 (the polynomial growth its power carries must not show), a
    /// rotation scaled by 0.5, a nilpotent shift (a delay line) and a
    /// balanced-away spread of scales.
    #[test]
    fn gelfands_radius_is_the_spectral_radius() {
        let jordan = DMatrix::from_fn(6, 6, |i, j| match j as i64 - i as i64 {
            0 => 0.99,
            1 => 1.0,
            _ => 0.0,
        });
        let (c, s) = (0.5 * 0.3f64.cos(), 0.5 * 0.3f64.sin());
        let rotation = DMatrix::from_row_slice(2, 2, &[c, -s, s, c]);
        let shift = DMatrix::from_fn(5, 5, |i, j| if i == j + 1 { 1.0 } else { 0.0 });
        let spread = DMatrix::from_row_slice(2, 2, &[0.9, 1e6, 0.0, 0.5]);
        for (m, rho) in [(jordan, 0.99), (rotation, 0.5), (shift, 0.0), (spread, 0.9)] {
            let got = gelfand_radius(&m).unwrap();
            assert!((got - rho).abs() < 1e-9, "{got} vs {rho}");
            // QR's eigenvalues of a defective block are off by about
            // eps^(1/size): 2e-3 here, which the squarings do not suffer.
            assert!((spectral_radius(&m).unwrap() - rho).abs() < 1e-2);
        }
        assert_eq!(gelfand_radius(&DMatrix::from_element(2, 2, f64::NAN)), None);
    }

    /// Regression: the row norm was zeroed before the convergence test, so
    /// every call ran all 100 sweeps. A balanced matrix needs one sweep; a
    /// badly scaled one a few, and comes out with row and column norms
    /// within a factor RADIX^2 of each other, its eigenvalues kept.
    #[test]
    fn balancing_stops_when_it_no_longer_helps() {
        let mut balanced =
            DMatrix::from_row_slice(3, 3, &[1.0, 2.0, 0.0, 2.0, 1.0, 2.0, 0.0, 2.0, 1.0]);
        assert_eq!(balance(&mut balanced), 1);
        let d = 1e6;
        let mut skewed = DMatrix::from_row_slice(
            3,
            3,
            &[1.0, 2.0 * d, 0.0, 2.0 / d, 1.0, 2.0 * d, 0.0, 2.0 / d, 1.0],
        );
        let sweeps = balance(&mut skewed);
        assert!(sweeps > 1 && sweeps < 100, "{sweeps}");
        for i in 0..3 {
            let c: f64 = (0..3)
                .filter(|&j| j != i)
                .map(|j| skewed[(j, i)].abs())
                .sum();
            let r: f64 = (0..3)
                .filter(|&j| j != i)
                .map(|j| skewed[(i, j)].abs())
                .sum();
            assert!(c / r < 4.0 && r / c < 4.0, "row {i}: c {c}, r {r}");
        }
    }

    /// Regression: a stable roll loop (found by a search) on which the QR
    /// iteration stalls, balanced, at its threefold motor eigenvalue; it was
    /// judged unstable. numpy.linalg.eigvals: -100.2453, -6.6667 (three
    /// times), -3.1817 +/- 3.5290j, -0.028965183483887 +/- 0.106573j.
    #[test]
    fn a_loop_the_balanced_iteration_stalls_on_still_gets_its_eigenvalues() {
        // Row by row: roll angle, rate, the four rotor speeds, the
        // integrator and the derivative filter.
        #[rustfmt::skip]
        let m = DMatrix::from_row_slice(8, 8, &[
            0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.0,
            0.0, 0.0, 0.03657288380903259, -0.03657288380903259, -0.03657288380903259, 0.03657288380903259, 0.0, -0.0,
            -15741.053478174557, 0.0, -6.66666666672268, 0.0, 0.0, 0.0, 1.8869184788815991, -15731.559498315153,
            15741.053478174557, 0.0, 0.0, -6.66666666672268, 0.0, 0.0, -1.8869184788815991, 15731.559498315153,
            15741.053478174557, 0.0, 0.0, 0.0, -6.66666666672268, 0.0, -1.8869184788815991, 15731.559498315153,
            -15741.053478174557, 0.0, 0.0, 0.0, 0.0, -6.66666666672268, 1.8869184788815991, -15731.559498315153,
            -1.0, -0.0, -0.0, -0.0, -0.0, -0.0, 0.0, 0.0,
            -100.0, -0.0, -0.0, -0.0, -0.0, -0.0, 0.0, -100.0,
        ]);
        let mut balanced = m.clone();
        balance(&mut balanced);
        assert!(
            nalgebra::linalg::Schur::try_new(balanced, f64::EPSILON, 8000).is_none(),
            "the case this guards: the balanced iteration stalls"
        );
        let l = eigenvalues(&m).expect("eigenvalues");
        let slowest = l.iter().map(|l| l.re).fold(f64::NEG_INFINITY, f64::max);
        assert!((slowest - -0.028965183483887).abs() < 1e-9, "{l:?}");
        let motors = l
            .iter()
            .filter(|l| (l.re + 6.666666666722).abs() < 1e-6)
            .count();
        assert_eq!(motors, 3, "{l:?}");
        assert!(l.iter().any(|l| (l.re + 100.24532998242).abs() < 1e-8));
    }

    /// A measured-rate derivative is the N -> infinity limit of the filtered
    /// one (with c = 0): the closed loops' slowest and fastest plant modes
    /// converge as N grows, in the full model and in each axis's own.
    #[test]
    fn a_measured_rate_derivative_is_the_limit_of_a_fast_filter() {
        let v = Vehicle::PAPER;
        let model = HoverModel::at_hover(&v, &v);
        let mut rate = Gains::PAPER;
        for axis in Axis::ALL {
            let g = rate.axis_mut(axis);
            g.c = 0.0;
            g.derivative = Derivative::MeasuredRate;
        }
        let fast = |n: f64| {
            let mut f = rate;
            for axis in Axis::ALL {
                let g = f.axis_mut(axis);
                g.derivative = Derivative::Filtered;
                g.n = n;
            }
            f
        };
        // The plant's modes (|lambda| < 50; the filter's own sit near -N).
        let slow_modes = |m: &DMatrix<f64>| {
            let mut l: Vec<Complex<f64>> = eigenvalues(m)
                .unwrap()
                .into_iter()
                .filter(|l| l.norm() < 50.0 && l.norm() > 1e-9)
                .collect();
            l.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
            l
        };
        let on_rate = slow_modes(&model.closed_loop(&rate));
        let gap = |n: f64| {
            let filtered = slow_modes(&model.closed_loop(&fast(n)));
            assert_eq!(filtered.len(), on_rate.len(), "N {n}");
            filtered
                .iter()
                .zip(&on_rate)
                .map(|(a, b)| (a - b).norm())
                .fold(0.0, f64::max)
        };
        let (g3, g5) = (gap(1e3), gap(1e5));
        assert!(g5 < 1e-2 && g5 < 0.05 * g3, "N 1e3: {g3}, N 1e5: {g5}");
        for axis in Axis::ALL {
            let plant = model.axis_plant(axis);
            let own = slow_modes(&plant.closed_loop(rate.axis(axis)));
            let wide = slow_modes(&plant.closed_loop(fast(1e6).axis(axis)));
            assert_eq!(own.len(), wide.len(), "{axis}");
            for (a, b) in own.iter().zip(&wide) {
                assert!((a - b).norm() < 1e-3, "{axis}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn hover_plant_is_the_spec_transfer_function() {
        let v = Vehicle::PAPER;
        let model = HoverModel::at_hover(&v, &v);
        for w in [0.1, 1.0, 7.0, 100.0] {
            let p = model.plant_response(w);
            let s = Complex::new(0.0, w);
            for axis in Axis::ALL {
                let j = v.axis_inertia(axis);
                let expected = Complex::new(1.0, 0.0) / (s * s * j * (s * v.tau_m_s + 1.0));
                let got = p[axis.index()];
                assert!(
                    (got - expected).norm() < 1e-7 * expected.norm(),
                    "{axis} at {w}: {got} vs {expected}"
                );
                let reduced = model.axis_plant(axis);
                assert!(
                    reduced.a.nrows() <= 6,
                    "{axis}: {} states",
                    reduced.a.nrows()
                );
                assert!((reduced.response(w) - got).norm() < 1e-9 * got.norm());
            }
        }
    }
}
