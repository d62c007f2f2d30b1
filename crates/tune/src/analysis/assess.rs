//! Stability assessment of a gain set at hover: the closed loop's eigenvalues
//! in continuous time and sampled at `control_hz` (with a verdict each), the
//! slowest and least-damped modes and the axis each belongs to, and every
//! axis's margins ([`crate::analysis::margins`]) with the loop broken at the plant input.
//!
//! At hover the four axes decouple and x, vx, y, vy feed nothing back
//! (position is not controlled by these loops); such states are split off
//! exactly (the matrix is block triangular) and reported as uncontrolled,
//! so the verdict is about the loops alone.

use nalgebra::{Complex, DMatrix, DVector};
use quadtune_sim::{
    Axis, AxisPlant, CascadeLoopGains, ControlGains, HoverModel, LowPass2p, Mixer, Scenario,
    Structure, Vehicle, idx,
};
use quadtune_sim::{ClosedLoopState, eigenvalues, spectral_radius};
use serde_json::{Value, json};

use crate::analysis::margins::{
    FrequencyGrid, Margins, cascade_response, margins_on, pid_response, sensitivity_peak,
};

/// Real parts above this [1/s] count as unstable (continuous time).
const CONTINUOUS_TOLERANCE: f64 = 1e-9;
/// Moduli above 1 + this count as unstable (sampled).
const DISCRETE_TOLERANCE: f64 = 1e-12;

/// A scenario's loops linearised at hover, with each axis's plant response
/// cached on the margin grid: [`LoopModel::margins`] then costs a few hundred
/// complex multiplications plus a few dozen exact solves to refine.
#[derive(Debug, Clone)]
pub struct LoopModel {
    model: HoverModel,
    axis_plants: [AxisPlant; 4],
    ts: f64,
    grid: FrequencyGrid,
    /// P(jw) on the grid, per axis.
    plant: [Vec<Complex<f64>>; 4],
    /// The cascade's own linearisation where its mixer differs from the
    /// PID's (PX4's allocation: normalised inputs), else `None`.
    cascade: Option<Box<CascadeLinear>>,
    /// The unit of each cascaded loop's output, from the controller's
    /// (nominal) vehicle ([`quadtune_sim::ControllerSettings::output_scale`]).
    authority: [f64; 4],
    /// The cascade as the flight stack flies it (spec 7e), where the
    /// scenario has a flight stack's delay, filters or allocation.
    flown: Option<Box<FlownLoop>>,
}

/// The plant seen through the cascade's mixer.
#[derive(Debug, Clone)]
struct CascadeLinear {
    model: HoverModel,
    axis_plants: [AxisPlant; 4],
    plant: [Vec<Complex<f64>>; 4],
}

/// The loop as flown (spec 7e): each axis's plant sampled with a
/// zero-order hold at the control rate, the transport delay in whole
/// periods, the gyro's Butterworth on the rate, the derivative's and the
/// yaw torque's first-order low-passes; its frequency response on the
/// grid below the Nyquist rate.
#[derive(Debug, Clone)]
struct FlownLoop {
    delay: i32,
    gyro: Option<LowPass2p>,
    yaw_alpha: f64,
    sampled: [SampledPlant; 4],
    grid: FrequencyGrid,
    /// (angle, rate) responses to the held plant input on `grid`, per axis.
    plant: [Vec<(Complex<f64>, Complex<f64>)>; 4],
}

/// An axis plant under zero-order hold: x+ = Phi x + Gamma u, its angle
/// c x and rate c A x read at the samples.
#[derive(Debug, Clone)]
struct SampledPlant {
    phi: DMatrix<f64>,
    gamma: DVector<f64>,
    c: DVector<f64>,
    ca: DVector<f64>,
}

impl SampledPlant {
    fn of(p: &AxisPlant, ts: f64) -> Self {
        let n = p.a.nrows();
        let mut aug = DMatrix::zeros(n + 1, n + 1);
        aug.view_mut((0, 0), (n, n)).copy_from(&(&p.a * ts));
        for i in 0..n {
            aug[(i, n)] = p.b[i] * ts;
        }
        let e = aug.exp();
        let ca = (p.c.transpose() * &p.a).transpose();
        Self {
            phi: e.view((0, 0), (n, n)).into_owned(),
            gamma: DVector::from_fn(n, |i, _| e[(i, n)]),
            c: p.c.clone(),
            ca,
        }
    }

    /// (angle, rate) per unit of held input at z = exp(j w ts).
    fn response(&self, w: f64, ts: f64) -> (Complex<f64>, Complex<f64>) {
        let n = self.phi.nrows();
        let z = Complex::from_polar(1.0, w * ts);
        let m = DMatrix::from_fn(n, n, |i, j| {
            let diag = if i == j { z } else { Complex::new(0.0, 0.0) };
            diag - Complex::new(self.phi[(i, j)], 0.0)
        });
        let rhs = DVector::from_fn(n, |i, _| Complex::new(self.gamma[i], 0.0));
        let nan = Complex::new(f64::NAN, f64::NAN);
        match m.lu().solve(&rhs) {
            Some(x) => {
                let dot = |v: &DVector<f64>| {
                    (0..n).fold(Complex::new(0.0, 0.0), |acc, i| acc + x[i] * v[i])
                };
                (dot(&self.c), dot(&self.ca))
            }
            None => (nan, nan),
        }
    }
}

impl FlownLoop {
    /// The sampled closed loop of the cascade `g` on `axis` as the rollout
    /// flies it, reference zero: the ZOH plant, the gyro Butterworth's two
    /// delay elements (direct form II), the previous filtered rate, the
    /// derivative filter, the integrator, the yaw torque filter and the
    /// delay line, each sample's update as a matrix on that state.
    fn closed_loop(&self, g: &CascadeLoopGains, unit: f64, axis: Axis, ts: f64) -> DMatrix<f64> {
        let p = &self.sampled[axis.index()];
        let n = p.phi.nrows();
        let gyro = self.gyro.filter(|_| axis != Axis::Altitude);
        let yaw = (axis == Axis::Yaw && self.yaw_alpha < 1.0).then_some(self.yaw_alpha);
        let delay = self.delay.max(0) as usize;
        // The state's layout.
        let (d1, d2) = (n, n + 1);
        let at = n + 2 * usize::from(gyro.is_some());
        let (prev, zf, integral) = (at, at + 1, at + 2);
        let yt = at + 3;
        let q0 = yt + usize::from(yaw.is_some());
        let size = q0 + delay;
        let row = || DVector::<f64>::zeros(size);
        // Rows over the state of this sample's signals.
        let mut w = row();
        for i in 0..n {
            w[i] = p.ca[i];
        }
        let (mut d0, mut wf) = (w.clone(), w.clone());
        if let Some(f) = gyro {
            let (b0, b1, b2, a1, a2) = f.coefficients();
            d0[d1] -= a1;
            d0[d2] -= a2;
            wf = &d0 * b0;
            wf[d1] += b1;
            wf[d2] += b2;
        }
        let mut raw = &wf * (1.0 / ts);
        raw[prev] -= 1.0 / ts;
        let alpha = g.derivative_alpha(ts);
        let mut z = &raw * alpha;
        z[zf] += 1.0 - alpha;
        let mut y = row();
        for i in 0..n {
            y[i] = p.c[i];
        }
        let e = &y * (-g.outer_p) - &wf;
        let mut u = (&e * (g.k * g.p) - &z * (g.k * g.d) - &y * (g.ff * g.outer_p)) * unit;
        u[integral] += unit;
        let out = match yaw {
            Some(a) => {
                let mut o = &u * a;
                o[yt] += 1.0 - a;
                o
            }
            None => u,
        };
        let applied = if delay > 0 {
            let mut r = row();
            r[q0 + delay - 1] = 1.0;
            r
        } else {
            out.clone()
        };
        let mut m = DMatrix::zeros(size, size);
        for i in 0..n {
            for j in 0..n {
                m[(i, j)] = p.phi[(i, j)];
            }
            for k in 0..size {
                m[(i, k)] += p.gamma[i] * applied[k];
            }
        }
        let mut set = |r: usize, v: &DVector<f64>| {
            for k in 0..size {
                m[(r, k)] = v[k];
            }
        };
        if gyro.is_some() {
            set(d1, &d0);
            let mut keep = row();
            keep[d1] = 1.0;
            set(d2, &keep);
        }
        set(prev, &wf);
        set(zf, &z);
        let mut next_i = &e * (g.k * g.i * ts);
        next_i[integral] += 1.0;
        set(integral, &next_i);
        if yaw.is_some() {
            set(yt, &out);
        }
        if delay > 0 {
            set(q0, &out);
            for j in 1..delay {
                let mut shift = row();
                shift[q0 + j - 1] = 1.0;
                set(q0 + j, &shift);
            }
        }
        m
    }

    /// Whether the flown loop of `g` on `axis` is stable: every eigenvalue
    /// of [`FlownLoop::closed_loop`] inside the unit circle.
    fn stable(&self, g: &CascadeLoopGains, unit: f64, axis: Axis, ts: f64) -> bool {
        spectral_radius(&self.closed_loop(g, unit, axis, ts))
            .is_some_and(|r| r < 1.0 - DISCRETE_TOLERANCE)
    }

    /// The flown loop of `scenario`'s controller on these axis plants, or
    /// `None` for a scenario without a flight stack (its margins stay the
    /// continuous loop's, as before spec 7).
    fn of(scenario: &Scenario, axis_plants: &[AxisPlant; 4]) -> Option<Self> {
        let c = &scenario.controller;
        let flight_stack = c.delay_s > 0.0
            || c.gyro_cutoff_hz > 0.0
            || c.yaw_torque_cutoff_hz > 0.0
            || c.allocation.is_some()
            || !scenario.sensors.is_perfect();
        if !flight_stack {
            return None;
        }
        let hz = scenario.simulation.control_hz;
        let ts = 1.0 / hz;
        let nyquist = std::f64::consts::PI * hz;
        let standard = FrequencyGrid::standard();
        let grid = FrequencyGrid {
            w: standard
                .w
                .into_iter()
                .filter(|&w| w < 0.999 * nyquist)
                .collect(),
        };
        let sampled = axis_plants.each_ref().map(|p| SampledPlant::of(p, ts));
        let plant = sampled
            .each_ref()
            .map(|p| grid.w.iter().map(|&w| p.response(w, ts)).collect());
        Some(Self {
            delay: c.delay_periods(hz) as i32,
            gyro: LowPass2p::new(hz, c.gyro_cutoff_hz),
            yaw_alpha: quadtune_sim::alpha(c.yaw_torque_cutoff_hz, ts),
            sampled,
            grid,
            plant,
        })
    }

    /// L(e^{j w ts}) of the cascade `g` on `axis`, its output unit `unit`,
    /// from the plant's (angle, rate) response `p`: with r = 0 the rollout's
    /// controller gives `u = -A F_yaw (C_y y + C_w w_f)`, `w_f = F_g w`,
    /// `C_y = (K P + I(z) + FF) P_out`,
    /// `C_w = K P + I(z) + K D alpha (1 - z^-1) / (ts (1 - (1 - alpha) z^-1))`,
    /// `I(z) = K i ts z^-1 / (1 - z^-1)` (the integrator of the previous
    /// sample), and the motors get it `delay` samples late.
    fn cascade_loop(
        &self,
        g: &CascadeLoopGains,
        unit: f64,
        axis: Axis,
        w: f64,
        p: (Complex<f64>, Complex<f64>),
        ts: f64,
    ) -> Complex<f64> {
        let one = Complex::new(1.0, 0.0);
        let z1 = Complex::from_polar(1.0, -w * ts);
        let integral = g.k * g.i * ts * z1 / (one - z1);
        let alpha = g.derivative_alpha(ts);
        let derivative = g.k * g.d * alpha * (one - z1) / (ts * (one - (1.0 - alpha) * z1));
        // The gyro's filter is on the body rates, not the climb rate.
        let gyro = match (self.gyro, axis) {
            (Some(f), Axis::Roll | Axis::Pitch | Axis::Yaw) => f.response(w, ts),
            _ => one,
        };
        let c_y = (g.k * g.p + integral + g.ff) * g.outer_p;
        let c_w = (g.k * g.p + integral + derivative) * gyro;
        let yaw = if axis == Axis::Yaw {
            quadtune_sim::alpha_response(self.yaw_alpha, w, ts)
        } else {
            one
        };
        let delay = z1.powi(self.delay);
        unit * yaw * delay * (c_y * p.0 + c_w * p.1)
    }
}

/// What [`LoopModel::axis_modes`] reads off an axis's modes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisModes {
    /// The closed loop is stable: every controlled eigenvalue in the open
    /// left half-plane, none of the others in the right.
    pub stable: bool,
    /// -1/Re of the slowest [s]; infinite if any is not stable (or the
    /// eigenvalues do not converge).
    pub slowest_time_constant_s: f64,
    /// -Re/|lambda| of the least damped (1 for real stable poles only;
    /// negative when unstable; -infinity without an answer).
    pub least_damping_ratio: f64,
}

/// One closed-loop mode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mode {
    /// The eigenvalue [1/s].
    pub eigenvalue: Complex<f64>,
    /// The axis whose states carry most of its eigenvector.
    pub axis: Axis,
    /// -1/Re [s] (infinite for Re >= 0).
    pub time_constant_s: f64,
    /// -Re/|lambda| (1 for a real stable pole, negative when unstable).
    pub damping_ratio: f64,
}

/// The verdict and numbers of [`LoopModel::assess`].
#[derive(Debug, Clone, PartialEq)]
pub struct Assessment {
    /// All closed-loop eigenvalues, continuous time, by decreasing real part.
    pub eigenvalues: Vec<Complex<f64>>,
    /// The eigenvalues of states that feed nothing back (x, vx, y, vy: 0).
    pub uncontrolled: Vec<(ClosedLoopState, Complex<f64>)>,
    /// The controlled modes, by decreasing real part.
    pub modes: Vec<Mode>,
    /// Every controlled eigenvalue in the open left half-plane.
    pub stable: bool,
    /// All sampled closed-loop eigenvalues, by decreasing modulus.
    pub discrete_eigenvalues: Vec<Complex<f64>>,
    /// Largest modulus of the controlled sampled eigenvalues.
    pub discrete_spectral_radius: f64,
    /// Every controlled sampled eigenvalue inside the unit circle.
    pub discrete_stable: bool,
    /// Margins per axis, by [`Axis::index`].
    pub margins: [Margins; 4],
}

impl Assessment {
    /// Stable in continuous time and as sampled.
    pub fn is_stable(&self) -> bool {
        self.stable && self.discrete_stable
    }

    /// The slowest mode (largest time constant) of `axis`, or of all if `None`.
    pub fn slowest(&self, axis: Option<Axis>) -> Option<&Mode> {
        self.modes
            .iter()
            .filter(|m| axis.is_none_or(|a| m.axis == a))
            .max_by(|a, b| a.time_constant_s.total_cmp(&b.time_constant_s))
    }

    /// The least-damped mode of `axis`, or of all if `None`.
    pub fn least_damped(&self, axis: Option<Axis>) -> Option<&Mode> {
        self.modes
            .iter()
            .filter(|m| axis.is_none_or(|a| m.axis == a))
            .min_by(|a, b| a.damping_ratio.total_cmp(&b.damping_ratio))
    }

    /// The JSON of `quadtune assess --json`.
    pub fn to_json(&self) -> Value {
        let pairs = |v: &[Complex<f64>]| v.iter().map(|z| json!([z.re, z.im])).collect::<Vec<_>>();
        let mode = |m: Option<&Mode>| {
            m.map(|m| {
                json!({
                    "eigenvalue": [m.eigenvalue.re, m.eigenvalue.im],
                    "axis": m.axis.name(),
                    "time_constant_s": finite_or_null(m.time_constant_s),
                    "damping_ratio": m.damping_ratio,
                })
            })
        };
        let mut axes = serde_json::Map::new();
        for axis in Axis::ALL {
            let mut m = margins_json(&self.margins[axis.index()]);
            m["slowest_mode"] = json!(mode(self.slowest(Some(axis))));
            m["least_damped_mode"] = json!(mode(self.least_damped(Some(axis))));
            axes.insert(axis.name().into(), m);
        }
        json!({
            "stable": self.is_stable(),
            "continuous_stable": self.stable,
            "discrete_stable": self.discrete_stable,
            "discrete_spectral_radius": self.discrete_spectral_radius,
            "eigenvalues": pairs(&self.eigenvalues),
            "discrete_eigenvalues": pairs(&self.discrete_eigenvalues),
            "uncontrolled_states": self.uncontrolled.iter().map(|(s, _)| state_name(*s)).collect::<Vec<_>>(),
            "slowest_mode": mode(self.slowest(None)),
            "least_damped_mode": mode(self.least_damped(None)),
            "axes": axes,
        })
    }
}

fn finite_or_null(x: f64) -> Value {
    if x.is_finite() { json!(x) } else { Value::Null }
}

/// The margin keys of `assess --json` (null where a margin does not exist).
pub fn margins_json(m: &Margins) -> Value {
    json!({
        "phase_margin_deg": m.phase_margin_deg,
        "crossover_rad_s": m.crossover_rad_s,
        "delay_margin_s": m.delay_margin_s,
        "gain_margin_upper": m.gain_margin_upper,
        "gain_margin_upper_freq_rad_s": m.gain_margin_upper_freq_rad_s,
        "gain_margin_lower": m.gain_margin_lower,
        "gain_margin_lower_freq_rad_s": m.gain_margin_lower_freq_rad_s,
        "ms": m.ms,
        "ms_freq_rad_s": m.ms_freq_rad_s,
        "mt": m.mt,
        "mt_freq_rad_s": m.mt_freq_rad_s,
    })
}

/// The margins table of the given axes, as `simulate` and `assess` print it.
pub fn margins_table(margins: &[Margins; 4], axes: &[Axis]) -> String {
    let opt = |v: Option<f64>, prec: usize| match v {
        Some(x) => format!("{x:>9.prec$}"),
        None => format!("{:>9}", "-"),
    };
    let mut s = format!(
        "{:<9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}\n",
        "axis", "PM_deg", "wc_rad/s", "DM_s", "GM_up", "@rad/s", "GM_low", "@rad/s", "Ms", "Mt"
    );
    for &axis in axes {
        let m = &margins[axis.index()];
        let _ = std::fmt::Write::write_fmt(
            &mut s,
            format_args!(
                "{:<9} {} {} {} {} {} {} {} {:>9.3} {:>9.3}\n",
                axis.name(),
                opt(m.phase_margin_deg, 2),
                opt(m.crossover_rad_s, 3),
                opt(m.delay_margin_s, 4),
                opt(m.gain_margin_upper, 3),
                opt(m.gain_margin_upper_freq_rad_s, 3),
                opt(m.gain_margin_lower, 5),
                opt(m.gain_margin_lower_freq_rad_s, 4),
                m.ms,
                m.mt
            ),
        );
    }
    s
}

/// A readable name of a closed-loop state.
pub fn state_name(s: ClosedLoopState) -> String {
    const PLANT: [&str; 16] = [
        "x",
        "y",
        "z",
        "vx",
        "vy",
        "vz",
        "roll",
        "pitch",
        "yaw",
        "roll_rate",
        "pitch_rate",
        "yaw_rate",
        "omega1",
        "omega2",
        "omega3",
        "omega4",
    ];
    match s {
        ClosedLoopState::Plant(i) => PLANT[i].to_string(),
        ClosedLoopState::Integral(a) => format!("{a}_integral"),
        ClosedLoopState::Filter(a) => format!("{a}_filter"),
        ClosedLoopState::PreviousRate(a) => format!("{a}_previous_rate"),
    }
}

impl LoopModel {
    /// The loops of `scenario`'s (nominal) vehicle at hover, margins on the standard grid.
    pub fn new(scenario: &Scenario) -> Self {
        Self::with_grid(scenario, FrequencyGrid::standard())
    }

    /// The loops of `plant` (a draw of `scenario`'s vehicle) flown by the
    /// controller built on the nominal vehicle, on the standard grid.
    pub fn of_plant(scenario: &Scenario, plant: &Vehicle) -> Self {
        Self::build(scenario, plant, FrequencyGrid::standard())
    }

    /// As [`LoopModel::new`] on another grid.
    pub fn with_grid(scenario: &Scenario, grid: FrequencyGrid) -> Self {
        Self::build(scenario, &scenario.vehicle, grid)
    }

    fn build(scenario: &Scenario, plant: &Vehicle, grid: FrequencyGrid) -> Self {
        let nominal = &scenario.vehicle;
        let linear = |mixer: &Mixer| {
            let model = HoverModel::through(plant, nominal, mixer);
            let axis_plants = Axis::ALL.map(|a| model.axis_plant(a));
            let on_grid = Axis::ALL.map(|a| {
                let p = &axis_plants[a.index()];
                grid.w.iter().map(|&w| p.response(w)).collect()
            });
            (model, axis_plants, on_grid)
        };
        let settings = &scenario.controller;
        let (model, axis_plants, plant) = linear(&Mixer::of(nominal, settings, Structure::Pid));
        let mixer = Mixer::of(nominal, settings, Structure::Cascade);
        let cascade = mixer.is_normalised().then(|| {
            let (model, axis_plants, plant) = linear(&mixer);
            Box::new(CascadeLinear {
                model,
                axis_plants,
                plant,
            })
        });
        let flown = FlownLoop::of(
            scenario,
            cascade.as_ref().map_or(&axis_plants, |c| &c.axis_plants),
        )
        .map(Box::new);
        Self {
            model,
            axis_plants,
            ts: scenario.simulation.control_period_s(),
            grid,
            plant,
            authority: settings.output_scale(&mixer, nominal),
            cascade,
            flown,
        }
    }

    /// The linearisation a structure's loops see: the PID's, or the
    /// cascade's through its own mixer.
    fn linear(
        &self,
        structure: Structure,
    ) -> (&HoverModel, &[AxisPlant; 4], &[Vec<Complex<f64>>; 4]) {
        match (&self.cascade, structure) {
            (Some(c), Structure::Cascade) => (&c.model, &c.axis_plants, &c.plant),
            _ => (&self.model, &self.axis_plants, &self.plant),
        }
    }

    /// The linear model.
    pub fn model(&self) -> &HoverModel {
        &self.model
    }

    /// L(jw) = C(jw) P(jw) of `axis` at any frequency (an exact solve), for
    /// either structure.
    pub fn loop_response(
        &self,
        gains: impl Into<ControlGains>,
        axis: Axis,
        w: f64,
    ) -> Complex<f64> {
        let gains = gains.into();
        if let (Some(f), ControlGains::Cascade(g)) = (&self.flown, &gains) {
            let p = f.sampled[axis.index()].response(w, self.ts);
            return f.cascade_loop(
                g.axis(axis),
                self.authority[axis.index()],
                axis,
                w,
                p,
                self.ts,
            );
        }
        let (_, plants, _) = self.linear(gains.structure());
        self.controller_response(&gains, axis, w) * plants[axis.index()].response(w)
    }

    /// C(jw) of one axis, the loop broken at the plant input: the PID, or
    /// the cascade as one controller (`docs/cascade.md`).
    fn controller_response(&self, gains: &ControlGains, axis: Axis, w: f64) -> Complex<f64> {
        match gains {
            ControlGains::Pid(g) => pid_response(g.axis(axis), w),
            ControlGains::Cascade(g) => {
                cascade_response(g.axis(axis), self.authority[axis.index()], w)
            }
        }
    }

    /// P(jw) of one axis at hover (through the PID's mixer).
    pub fn plant_response(&self, axis: Axis, w: f64) -> Complex<f64> {
        self.axis_plants[axis.index()].response(w)
    }

    /// Whether the cascade's margins are those of the loop as flown
    /// (sampled, delayed, filtered: spec 7e) rather than the continuous one.
    pub fn flown(&self) -> bool {
        self.flown.is_some()
    }

    /// The grid an axis's margins are found on, and L on it, from the
    /// cached plant response.
    fn loop_on_grid(&self, gains: &ControlGains, axis: Axis) -> (&[f64], Vec<Complex<f64>>) {
        if let (Some(f), ControlGains::Cascade(g)) = (&self.flown, gains) {
            let (g, unit) = (g.axis(axis), self.authority[axis.index()]);
            let values = f
                .grid
                .w
                .iter()
                .zip(&f.plant[axis.index()])
                .map(|(&w, &p)| f.cascade_loop(g, unit, axis, w, p, self.ts))
                .collect();
            return (&f.grid.w, values);
        }
        let (_, _, plant) = self.linear(gains.structure());
        let values = self
            .grid
            .w
            .iter()
            .zip(&plant[axis.index()])
            .map(|(&w, &p)| self.controller_response(gains, axis, w) * p)
            .collect();
        (&self.grid.w, values)
    }

    /// The margins of one axis's loop, for either structure.
    pub fn margins(&self, gains: impl Into<ControlGains>, axis: Axis) -> Margins {
        let gains = gains.into();
        let (grid, values) = self.loop_on_grid(&gains, axis);
        margins_on(grid, &values, &|w| self.loop_response(gains, axis, w))
    }

    /// Ms of one axis's loop: [`Margins::ms`] of [`LoopModel::margins`],
    /// without the crossings (what a search needs, at a fraction of the cost).
    pub fn ms(&self, gains: impl Into<ControlGains>, axis: Axis) -> f64 {
        let gains = gains.into();
        let (grid, values) = self.loop_on_grid(&gains, axis);
        sensitivity_peak(grid, &values, &|w| self.loop_response(gains, axis, w)).1
    }

    /// Whether `axis`'s continuous closed loop is stable (its own small
    /// realisation: the axes decouple at hover), for either structure.
    pub fn axis_stable(&self, gains: impl Into<ControlGains>, axis: Axis) -> bool {
        self.axis_modes(gains, axis).stable
    }

    /// The verdict, the slowest and the least damped of `axis`'s controlled
    /// modes, from one eigenvalue solve of its own realisation.
    pub fn axis_modes(&self, gains: impl Into<ControlGains>, axis: Axis) -> AxisModes {
        let (controlled, uncontrolled) = self.axis_eigenvalues(&gains.into(), axis);
        let stable = controlled
            .as_ref()
            .is_some_and(|ls| continuous_stable(ls, uncontrolled.iter().copied()));
        let Some(ls) = controlled.filter(|ls| !ls.is_empty()) else {
            return AxisModes {
                stable,
                slowest_time_constant_s: f64::INFINITY,
                least_damping_ratio: f64::NEG_INFINITY,
            };
        };
        let largest = ls.iter().map(|l| l.re).fold(f64::NEG_INFINITY, f64::max);
        AxisModes {
            stable,
            slowest_time_constant_s: time_constant_s(largest),
            least_damping_ratio: ls.iter().map(damping_ratio).fold(f64::INFINITY, f64::min),
        }
    }

    /// The eigenvalues of `axis`'s closed loop: those of the states in the
    /// loop (`None` if the iteration fails), and the real ones of the
    /// states that feed nothing back.
    fn axis_eigenvalues(
        &self,
        gains: &ControlGains,
        axis: Axis,
    ) -> (Option<Vec<Complex<f64>>>, Vec<f64>) {
        let plant = &self.linear(gains.structure()).1[axis.index()];
        let m = match gains {
            ControlGains::Pid(g) => plant.closed_loop(g.axis(axis)),
            ControlGains::Cascade(g) => {
                plant.cascade_closed_loop(g.axis(axis), self.authority[axis.index()])
            }
        };
        let (controlled, uncontrolled) = split_uncontrolled(&m);
        (
            eigenvalues(&submatrix(&m, &controlled)),
            uncontrolled.into_iter().map(|(_, l)| l).collect(),
        )
    }

    /// Eigenvalues, verdicts, modes and margins of `gains`, of either
    /// structure.
    pub fn assess(&self, gains: impl Into<ControlGains>) -> Assessment {
        let gains = gains.into();
        let (continuous, sampled) = match &gains {
            ControlGains::Pid(g) => (
                self.model.closed_loop(g),
                self.model.sampled_closed_loop(g, self.ts),
            ),
            ControlGains::Cascade(g) => {
                let model = self.linear(Structure::Cascade).0;
                (
                    model.cascade_closed_loop(g, &self.authority),
                    model.sampled_cascade_closed_loop(g, &self.authority, self.ts),
                )
            }
        };
        let continuous = mixer_coordinates(&continuous);
        let (controlled, uncontrolled) = split_uncontrolled(&continuous);
        // A QR iteration that does not converge counts as unstable: NaN poles.
        let nan = Complex::new(f64::NAN, f64::NAN);
        let tagged = eigenvalues_by_component(&continuous, &controlled)
            .unwrap_or_else(|| vec![(nan, Axis::Roll); controlled.len()]);
        let lambdas: Vec<Complex<f64>> = tagged.iter().map(|t| t.0).collect();
        let mut modes: Vec<Mode> = tagged
            .iter()
            .map(|&(l, axis)| Mode {
                eigenvalue: l,
                axis,
                time_constant_s: time_constant_s(l.re),
                damping_ratio: damping_ratio(&l),
            })
            .collect();
        modes.sort_by(|a, b| b.eigenvalue.re.total_cmp(&a.eigenvalue.re));
        let stable = continuous_stable(&lambdas, uncontrolled.iter().map(|&(_, l)| l));
        let uncontrolled: Vec<_> = uncontrolled
            .into_iter()
            .map(|(i, l)| (ClosedLoopState::at(i), Complex::new(l, 0.0)))
            .collect();
        let mut eigenvalues: Vec<Complex<f64>> = lambdas.clone();
        eigenvalues.extend(uncontrolled.iter().map(|&(_, l)| l));
        eigenvalues.sort_by(|a, b| b.re.total_cmp(&a.re).then(b.im.total_cmp(&a.im)));

        let sampled = mixer_coordinates(&sampled);
        let (d_controlled, d_uncontrolled) = split_uncontrolled(&sampled);
        let d_lambdas: Vec<Complex<f64>> = eigenvalues_by_component(&sampled, &d_controlled)
            .map(|t| t.into_iter().map(|x| x.0).collect())
            .unwrap_or_else(|| vec![nan; d_controlled.len()]);
        let discrete_spectral_radius = d_lambdas.iter().map(|z| z.norm()).fold(0.0, |a: f64, b| {
            if b.is_nan() { f64::NAN } else { a.max(b) }
        });
        // As flown (spec 7e), each cascaded loop with its delay and filters
        // must be stable too.
        let flown_stable = match (&self.flown, &gains) {
            (Some(f), ControlGains::Cascade(g)) => Axis::ALL
                .iter()
                .all(|&a| f.stable(g.axis(a), self.authority[a.index()], a, self.ts)),
            _ => true,
        };
        let discrete_stable = discrete_spectral_radius < 1.0 - DISCRETE_TOLERANCE
            && flown_stable
            && d_uncontrolled
                .iter()
                .all(|&(_, z)| z.abs() <= 1.0 + DISCRETE_TOLERANCE);
        let mut discrete_eigenvalues = d_lambdas;
        discrete_eigenvalues.extend(d_uncontrolled.iter().map(|&(_, z)| Complex::new(z, 0.0)));
        discrete_eigenvalues.sort_by(|a, b| b.norm().total_cmp(&a.norm()));

        Assessment {
            eigenvalues,
            uncontrolled,
            modes,
            stable,
            discrete_eigenvalues,
            discrete_spectral_radius,
            discrete_stable,
            margins: Axis::ALL.map(|a| self.margins(gains, a)),
        }
    }
}

/// Splits the states into those in the loop and those that feed nothing back
/// (whose column, off the diagonal, is zero in every remaining row), found
/// repeatedly; the latter's eigenvalues are their diagonal entries, since the
/// matrix is block triangular in that order.
/// Whether a continuous closed loop with poles `controlled`, and real
/// poles `uncontrolled` of the states that feed nothing back, is stable:
/// the first strictly in the left half-plane, the others at most on the axis.
fn continuous_stable(
    controlled: &[Complex<f64>],
    mut uncontrolled: impl Iterator<Item = f64>,
) -> bool {
    controlled.iter().all(|l| l.re < -CONTINUOUS_TOLERANCE)
        && uncontrolled.all(|l| l <= CONTINUOUS_TOLERANCE)
}

/// The time constant of a mode of real part `re` [s]: infinite unless it decays.
fn time_constant_s(re: f64) -> f64 {
    if re < 0.0 { -1.0 / re } else { f64::INFINITY }
}

/// The damping ratio of the mode `l`, -Re / |l| (0 at the origin).
fn damping_ratio(l: &Complex<f64>) -> f64 {
    if l.norm() > 0.0 {
        -l.re / l.norm()
    } else {
        0.0
    }
}

fn split_uncontrolled(m: &DMatrix<f64>) -> (Vec<usize>, Vec<(usize, f64)>) {
    let n = m.nrows();
    let mut kept: Vec<usize> = (0..n).collect();
    let mut removed = Vec::new();
    loop {
        let found = kept
            .iter()
            .position(|&j| kept.iter().all(|&i| i == j || m[(i, j)] == 0.0));
        match found {
            Some(p) => {
                let j = kept.remove(p);
                removed.push((j, m[(j, j)]));
            }
            None => return (kept, removed),
        }
    }
}

fn submatrix(m: &DMatrix<f64>, keep: &[usize]) -> DMatrix<f64> {
    DMatrix::from_fn(keep.len(), keep.len(), |i, j| m[(keep[i], keep[j])])
}

/// The closed loop with the four rotor speeds replaced by the mixer's
/// coordinates (thrust, roll, pitch, yaw: the columns of eqs. 27-30, which
/// are orthogonal), a similarity that leaves the eigenvalues alone and makes
/// the axes decouple at hover.
fn mixer_coordinates(m: &DMatrix<f64>) -> DMatrix<f64> {
    const MIX: [[f64; 4]; 4] = [
        [1.0, 1.0, 1.0, -1.0],
        [1.0, -1.0, 1.0, 1.0],
        [1.0, -1.0, -1.0, -1.0],
        [1.0, 1.0, -1.0, 1.0],
    ];
    let n = m.nrows();
    let mut t = DMatrix::identity(n, n);
    let mut t_inv = DMatrix::identity(n, n);
    for i in 0..4 {
        for j in 0..4 {
            t[(idx::OMEGA + i, idx::OMEGA + j)] = MIX[i][j];
            t_inv[(idx::OMEGA + j, idx::OMEGA + i)] = MIX[i][j] / 4.0;
        }
    }
    t_inv * m * t
}

/// Eigenvalues of the `states` block of `m`, component by component of its
/// coupling graph (entries below 1e-12 of the largest count as zero), each
/// tagged with the axis most of the component's states belong to. The
/// identical roll and pitch blocks give repeated eigenvalues, on which one QR
/// iteration over the whole block can stall; each block alone does not.
fn eigenvalues_by_component(
    m: &DMatrix<f64>,
    states: &[usize],
) -> Option<Vec<(Complex<f64>, Axis)>> {
    let n = states.len();
    let big = states
        .iter()
        .flat_map(|&i| states.iter().map(move |&j| m[(i, j)].abs()))
        .fold(0.0f64, f64::max);
    let linked = |a: usize, b: usize| {
        let (i, j) = (states[a], states[b]);
        m[(i, j)].abs() > 1e-12 * big || m[(j, i)].abs() > 1e-12 * big
    };
    let mut component = vec![usize::MAX; n];
    let mut out = Vec::with_capacity(n);
    for start in 0..n {
        if component[start] != usize::MAX {
            continue;
        }
        let mut members = vec![start];
        component[start] = start;
        let mut k = 0;
        while k < members.len() {
            let a = members[k];
            for (b, c) in component.iter_mut().enumerate() {
                if *c == usize::MAX && linked(a, b) {
                    *c = start;
                    members.push(b);
                }
            }
            k += 1;
        }
        members.sort_unstable();
        let keep: Vec<usize> = members.iter().map(|&a| states[a]).collect();
        let mut votes = [0usize; 4];
        for &s in &keep {
            if let Some(axis) = axis_of(ClosedLoopState::at(s)) {
                votes[axis.index()] += 1;
            }
        }
        let axis = Axis::ALL[(0..4)
            .max_by_key(|&a| (votes[a], usize::MAX - a))
            .unwrap_or(0)];
        for l in eigenvalues(&submatrix(m, &keep))? {
            out.push((l, axis));
        }
    }
    Some(out)
}

/// The axis a closed-loop state belongs to (motor states in mixer coordinates).
fn axis_of(s: ClosedLoopState) -> Option<Axis> {
    match s {
        ClosedLoopState::Integral(a)
        | ClosedLoopState::Filter(a)
        | ClosedLoopState::PreviousRate(a) => Some(a),
        ClosedLoopState::Plant(i) => match i {
            idx::PHI | idx::PHI_RATE => Some(Axis::Roll),
            idx::THETA | idx::THETA_RATE => Some(Axis::Pitch),
            idx::PSI | idx::PSI_RATE => Some(Axis::Yaw),
            idx::Z | idx::VZ => Some(Axis::Altitude),
            // In mixer coordinates: thrust, roll, pitch, yaw.
            i if i == idx::OMEGA => Some(Axis::Altitude),
            i if i == idx::OMEGA + 1 => Some(Axis::Roll),
            i if i == idx::OMEGA + 2 => Some(Axis::Pitch),
            i if i == idx::OMEGA + 3 => Some(Axis::Yaw),
            _ => None,
        },
    }
}
