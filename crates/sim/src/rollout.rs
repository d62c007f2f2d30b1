//! One rollout: a case flown from hover by the controller at `control_hz` with
//! zero-order hold, the plant integrated by RK4; where the scenario asks,
//! the body rates pass a gyro (noise, tones, PX4's low-pass) on their way to
//! the loops, and the motor commands a delay line on theirs (spec 7).
//! Samples go to an [`Observer`] (a metric accumulator, a [`Trajectory`]
//! recorder, or both), so a rollout keeps only what its observer asks for.
//! The step loop allocates nothing (the delay line's ring is filled once). Rollouts that share a case fly in batches, lane by lane in
//! lock-step ([`run_batch`]), so that the arithmetic vectorises across them;
//! a batch may have one [`BatchObserver`] for all its lanes and a
//! [`Cutoff`] that stops lanes whose outcome is already settled
//! ([`run_batch_observed`]), and may pause once few lanes fly, to go on in
//! a narrower batch ([`run_batch_narrowing`]).

use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_xoshiro::Xoshiro256PlusPlus;

use crate::Axis;
use crate::cascade::CascadeGains;
use crate::controller::{ControlOutput, ControllerSettings, FlightController, Gains};
use crate::dynamics::{External, Plant, PlantLanes, STATE_LEN, State, StateLanes, idx};
use crate::filter::{LowPass2p, LowPass2pState};
use crate::integrator::rk4_step;
use crate::lanes::{Lanes, Mask, gather};
use crate::scenario::{Case, Draw, Scenario, Sensors, SimSettings};
use crate::structure::ControlGains;
use crate::vehicle::Vehicle;

/// Above this distance from the origin [m] a rollout has diverged.
pub const DIVERGED_DISTANCE_M: f64 = 1e4;

/// Everything one rollout needs.
#[derive(Debug, Clone, Copy)]
pub struct RolloutSpec<'a> {
    /// The vehicle that flies (a Monte Carlo draw, or the nominal one).
    pub plant: Vehicle,
    /// The controller's model of it (mixer, hover feed-forward).
    pub nominal: Vehicle,
    /// The four loops' gains, of either structure.
    pub gains: ControlGains,
    /// Anti-windup and tilt compensation.
    pub controller: ControllerSettings,
    /// Controller rate and integrator step.
    pub sim: SimSettings,
    /// What to fly.
    pub case: &'a Case,
    /// What the gyro adds to the rates the loops read.
    pub sensors: &'a Sensors,
    /// Seed of this rollout's sensor noise.
    pub noise_seed: u64,
    /// How far [s] the case's later disturbances move in this draw
    /// ([`Scenario::disturbance_shift_s`]).
    pub disturbance_shift_s: f64,
}

impl<'a> RolloutSpec<'a> {
    /// Case `case_index` of `scenario` on a draw, with `gains`; `seed` seeds the
    /// parameter draw and the noise.
    pub fn new(
        scenario: &'a Scenario,
        case_index: usize,
        gains: impl Into<ControlGains>,
        draw: Draw,
        seed: u64,
    ) -> Self {
        Self {
            plant: scenario.plant(draw, seed),
            nominal: scenario.vehicle,
            gains: gains.into(),
            controller: scenario.controller,
            sim: scenario.simulation,
            case: &scenario.cases[case_index],
            sensors: &scenario.sensors,
            noise_seed: scenario.noise_seed(case_index, draw, seed),
            disturbance_shift_s: scenario.disturbance_shift_s(draw, seed),
        }
    }
}

/// How a rollout ended: an outcome, not an error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RolloutStatus {
    /// Flew to the end of the case.
    Completed,
    /// Stopped at sample time `t_s` for `reason`.
    Diverged {
        /// Simulation time of the first diverged sample [s].
        t_s: f64,
        /// What gave out.
        reason: Divergence,
    },
    /// Stopped at sample time `t_s` by the batch's [`Cutoff`]: what it
    /// measures was already known to be worse than its caller needs, or
    /// its caller stopped (a cancel).
    CutShort {
        /// Simulation time of the last observed sample [s].
        t_s: f64,
    },
}

/// Why a rollout was declared diverged (spec section 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Divergence {
    /// A state became NaN or infinite.
    NonFinite,
    /// |phi| or |theta| exceeded pi/2: the vehicle flipped.
    Flipped,
    /// The vehicle left the 1e4 m sphere around the origin.
    FlewAway,
}

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Divergence::NonFinite => "a state became non-finite",
            Divergence::Flipped => "roll or pitch passed 90 deg",
            Divergence::FlewAway => "the vehicle left the 10 km sphere",
        })
    }
}

/// One control sample as the observer sees it.
#[derive(Debug, Clone, Copy)]
pub struct Sample<'a> {
    /// Sample number k.
    pub k: usize,
    /// t_k = k / control_hz [s].
    pub t: f64,
    /// The true plant state at t_k (not the noisy measurement).
    pub state: &'a State,
    /// References at t_k, indexed by [`Axis::index`].
    pub reference: &'a [f64; 4],
    /// The controller's output, held over [t_k, t_k+1).
    pub control: &'a ControlOutput,
}

impl Sample<'_> {
    /// The true output of `axis` (roll, pitch, yaw [rad] or altitude [m]).
    #[inline]
    pub fn output(&self, axis: Axis) -> f64 {
        self.state[axis.state_index()]
    }
}

/// Receives every sample of a rollout, in order.
pub trait Observer {
    /// Called once per control sample, k = 0 ..= K (the last one at the end time).
    fn observe(&mut self, sample: &Sample<'_>);
}

impl Observer for () {
    fn observe(&mut self, _: &Sample<'_>) {}
}

impl<A: Observer, B: Observer> Observer for (A, B) {
    #[inline]
    fn observe(&mut self, sample: &Sample<'_>) {
        self.0.observe(sample);
        self.1.observe(sample);
    }
}

impl<O: Observer + ?Sized> Observer for &mut O {
    #[inline]
    fn observe(&mut self, sample: &Sample<'_>) {
        (**self).observe(sample);
    }
}

/// One control sample of a whole batch, as a [`BatchObserver`] sees it.
#[derive(Debug, Clone, Copy)]
pub struct BatchSample<'a, const L: usize> {
    /// Sample number k.
    pub k: usize,
    /// t_k = k / control_hz [s].
    pub t: f64,
    /// The true plant states, lane by lane (a lane no longer flying holds
    /// hover).
    pub state: &'a StateLanes<L>,
    /// References at t_k, indexed by [`Axis::index`] (common to the lanes).
    pub reference: &'a [f64; 4],
    /// The controller's outputs, lane by lane.
    pub control: &'a ControlOutput<Lanes<L>, Mask<L>>,
    /// The lanes still flying: only these are observed.
    pub flying: &'a Mask<L>,
}

/// Receives every sample of a batch, all lanes at once. Per-lane
/// [`Observer`]s are one through [`EachLane`].
pub trait BatchObserver<const L: usize> {
    /// Called once per control sample, k = 0 ..= K.
    fn observe(&mut self, sample: &BatchSample<'_, L>);
}

/// Lane i's samples to observer i, for the lanes still flying.
#[derive(Debug)]
pub struct EachLane<'a, O, const L: usize>(pub &'a mut [O; L]);

impl<O: Observer, const L: usize> BatchObserver<L> for EachLane<'_, O, L> {
    #[inline(always)]
    fn observe(&mut self, s: &BatchSample<'_, L>) {
        for (l, observer) in self.0.iter_mut().enumerate() {
            if !s.flying[l] {
                continue;
            }
            let state: State = std::array::from_fn(|i| s.state[i].0[l]);
            let lane = |v: &[Lanes<L>; 4]| [v[0].0[l], v[1].0[l], v[2].0[l], v[3].0[l]];
            observer.observe(&Sample {
                k: s.k,
                t: s.t,
                state: &state,
                reference: s.reference,
                control: &ControlOutput {
                    loop_output: lane(&s.control.loop_output),
                    commanded: lane(&s.control.commanded),
                    omega_cmd: lane(&s.control.omega_cmd),
                    saturated: s.control.saturated[l],
                    rates: lane(&s.control.rates),
                    loop_error: lane(&s.control.loop_error),
                },
            });
        }
    }
}

/// What a rollout reports besides its samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RolloutReport {
    /// Completed or diverged.
    pub status: RolloutStatus,
    /// Samples observed.
    pub samples: usize,
    /// Samples at which the mixer clamped a rotor.
    pub saturated_samples: usize,
}

/// How a rollout advances its plants by one integrator step.
pub trait Stepper {
    /// Advances every lane of `x` by `h` with the rotor commands and
    /// external loads held; `plants` and `each` are the lanes' plants.
    fn step<const L: usize>(
        plants: &PlantLanes<L>,
        each: &[Plant; L],
        x: &mut StateLanes<L>,
        h: f64,
        omega_cmd: &[Lanes<L>; 4],
        ext: &External<Lanes<L>>,
    );
}

/// The fast step: [`PlantLanes::rk4_step`], all lanes at once.
#[derive(Debug, Clone, Copy, Default)]
pub struct Fast;

impl Stepper for Fast {
    #[inline(always)]
    fn step<const L: usize>(
        plants: &PlantLanes<L>,
        _: &[Plant; L],
        x: &mut StateLanes<L>,
        h: f64,
        omega_cmd: &[Lanes<L>; 4],
        ext: &External<Lanes<L>>,
    ) {
        plants.rk4_step(x, h, omega_cmd, ext);
    }
}

/// The straightforward step the fast one must match: one lane at a time,
/// [`rk4_step`] over the whole [`Plant::derivative`] (libm's `sin_cos` at
/// every stage).
#[derive(Debug, Clone, Copy, Default)]
pub struct Straightforward;

impl Stepper for Straightforward {
    fn step<const L: usize>(
        _: &PlantLanes<L>,
        each: &[Plant; L],
        x: &mut StateLanes<L>,
        h: f64,
        omega_cmd: &[Lanes<L>; 4],
        ext: &External<Lanes<L>>,
    ) {
        for (l, plant) in each.iter().enumerate() {
            let mut xl: State = std::array::from_fn(|i| x[i].0[l]);
            let cmd = omega_cmd.map(|w| w.0[l]);
            let ext = ext.lane(l);
            rk4_step(&mut xl, 0.0, h, |_, xi| plant.derivative(xi, &cmd, &ext));
            for i in 0..STATE_LEN {
                x[i].0[l] = xl[i];
            }
        }
    }
}

/// Decides, every [`Cutoff::EVERY`] samples, which lanes of a batch need
/// fly no further (a tuner's candidate already known to be worse than the
/// point it is compared with). A cut lane ends [`RolloutStatus::CutShort`]
/// and costs the others nothing; the other lanes fly on bit for bit.
pub trait Cutoff<B, const L: usize> {
    /// Whether this cutoff ever cuts (a batch without one checks nothing).
    const ACTIVE: bool = true;
    /// Samples between two checks.
    const EVERY: usize = 25;
    /// Lane i may stop (it is still flying if `flying[i]`), from what the
    /// batch's observer has seen so far and the samples at which the mixer
    /// clamped each lane's rotors so far (`saturated[i]`).
    fn cut(&mut self, observer: &B, flying: &[bool; L], saturated: &[usize; L]) -> [bool; L];
    /// Whether the lanes still `flying` after a check would fit a narrower
    /// batch, so that [`run_batch_narrowing`] should pause (default never).
    fn narrows(&self, flying: &[bool; L]) -> bool {
        let _ = flying;
        false
    }
}

/// The cutoff that never cuts.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoCutoff;

impl<B, const L: usize> Cutoff<B, L> for NoCutoff {
    const ACTIVE: bool = false;
    #[inline(always)]
    fn cut(&mut self, _: &B, _: &[bool; L], _: &[usize; L]) -> [bool; L] {
        [false; L]
    }
}

/// Flies `spec`, feeding every sample to `observer`.
pub fn run(spec: &RolloutSpec<'_>, observer: &mut impl Observer) -> RolloutReport {
    let [report] = run_batch_with::<Fast, 1, _>(&[*spec], &mut [observer]);
    report
}

/// [`run_batch`] with one observer of the whole batch, and lanes stopped
/// early where `cutoff` says so; the lanes it does not cut are bit for bit
/// those of [`run_batch`].
pub fn run_batch_observed<const L: usize, B: BatchObserver<L>, C: Cutoff<B, L>>(
    specs: &[RolloutSpec<'_>; L],
    observer: &mut B,
    cutoff: &mut C,
) -> [RolloutReport; L] {
    dispatch::<Fast, L, B, C>(Flight::new(specs), observer, cutoff, false).landed()
}

/// [`run_batch_observed`] that pauses where [`Cutoff::narrows`] says the
/// lanes still flying would fit a narrower batch: the caller takes the
/// paused batch's lanes into one ([`Paused::narrowed`]) and flies it on
/// ([`Paused::resume`]). Every lane's samples and report are those of
/// [`run_batch_observed`], bit for bit, however often the batch narrows.
pub fn run_batch_narrowing<'s, const L: usize, B: BatchObserver<L>, C: Cutoff<B, L>>(
    specs: &[RolloutSpec<'s>; L],
    observer: &mut B,
    cutoff: &mut C,
) -> Flown<'s, L> {
    dispatch::<Fast, L, B, C>(Flight::new(specs), observer, cutoff, true)
}

/// How far a batch flew: to its end, or to a pause.
#[derive(Debug)]
pub enum Flown<'s, const L: usize> {
    /// Every lane ended: the reports, lane by lane.
    Landed([RolloutReport; L]),
    /// Stopped between two samples, some lanes still flying.
    Paused(Paused<'s, L>),
}

impl<const L: usize> Flown<'_, L> {
    /// The reports of a batch flown without pausing.
    fn landed(self) -> [RolloutReport; L] {
        match self {
            Flown::Landed(reports) => reports,
            Flown::Paused(_) => unreachable!("a batch that may not pause flies to its end"),
        }
    }
}

/// A batch stopped between two samples by [`run_batch_narrowing`].
#[derive(Debug)]
pub struct Paused<'s, const L: usize>(Box<Flight<'s, L>>);

impl<'s, const L: usize> Paused<'s, L> {
    /// Each lane's report if it has ended (`None`: still flying).
    pub fn ended(&self) -> &[Option<RolloutReport>; L] {
        &self.0.ended
    }

    /// The batch whose lane i is lane `from[i]` of this one, states, noise
    /// streams and all (a lane taken twice flies twice, bit for bit alike).
    pub fn narrowed<const M: usize>(&self, from: &[usize; M]) -> Paused<'s, M> {
        let f = &self.0;
        let specs = gather(&f.specs, from);
        Paused(Box::new(Flight {
            plants: PlantLanes::of(&specs.each_ref().map(|s| &s.plant)),
            each: gather(&f.each, from),
            controller: f.controller.gathered(from),
            rngs: gather(&f.rngs, from),
            x: f.x.each_ref().map(|v| v.gather(from)),
            gyro: f.gyro.gathered(from),
            delay: f.delay.gathered(from),
            saturated_samples: gather(&f.saturated_samples, from),
            ended: gather(&f.ended, from),
            next: f.next,
            specs,
        }))
    }

    /// Flies on from the pause, as [`run_batch_narrowing`]: `observer` and
    /// `cutoff` are those of this batch's lanes, as they stood at the pause.
    pub fn resume<B: BatchObserver<L>, C: Cutoff<B, L>>(
        self,
        observer: &mut B,
        cutoff: &mut C,
    ) -> Flown<'s, L> {
        dispatch::<Fast, L, B, C>(*self.0, observer, cutoff, true)
    }
}

/// Flies `L` rollouts in lock-step, lane i `specs[i]` observed by
/// `observers[i]`: one structure-of-arrays pass whose arithmetic the
/// compiler vectorises across the lanes. Lane i's samples and report are
/// bit for bit those of [`run`] on `specs[i]` alone.
///
/// # Panics
/// If the specs do not share one case, simulation and controller settings,
/// nominal vehicle and gyroscopic model (they may differ in gains, plant
/// draw and noise seed).
pub fn run_batch<const L: usize, O: Observer>(
    specs: &[RolloutSpec<'_>; L],
    observers: &mut [O; L],
) -> [RolloutReport; L] {
    run_batch_with::<Fast, L, O>(specs, observers)
}

/// [`run_batch`] with the plants advanced by `S` (benchmarks and tests fly
/// [`Straightforward`] beside [`Fast`]). On x86-64 the batch runs in code
/// compiled for AVX-512F (8 lanes or more) or AVX2 when the CPU has them
/// (checked at run time); the results are the same to the bit, because the
/// compiler neither fuses nor reorders floating-point operations.
pub fn run_batch_with<S: Stepper, const L: usize, O: Observer>(
    specs: &[RolloutSpec<'_>; L],
    observers: &mut [O; L],
) -> [RolloutReport; L] {
    let flight = Flight::new(specs);
    dispatch::<S, L, _, NoCutoff>(flight, &mut EachLane(observers), &mut NoCutoff, false).landed()
}

#[inline(always)]
fn dispatch<'s, S: Stepper, const L: usize, B: BatchObserver<L>, C: Cutoff<B, L>>(
    flight: Flight<'s, L>,
    observer: &mut B,
    cutoff: &mut C,
    pause: bool,
) -> Flown<'s, L> {
    #[cfg(target_arch = "x86_64")]
    if L >= 8 && std::arch::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU has AVX-512F, checked just above.
        return unsafe { fly_avx512::<S, L, B, C>(flight, observer, cutoff, pause) };
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked just above.
        return unsafe { fly_avx2::<S, L, B, C>(flight, observer, cutoff, pause) };
    }
    fly::<S, L, B, C>(flight, observer, cutoff, pause)
}

/// [`run_batch_with`] compiled for the baseline instruction set only, with
/// no dispatch: what tests hold the dispatched code to.
pub fn run_batch_portable<S: Stepper, const L: usize, O: Observer>(
    specs: &[RolloutSpec<'_>; L],
    observers: &mut [O; L],
) -> [RolloutReport; L] {
    let flight = Flight::new(specs);
    fly::<S, L, _, NoCutoff>(flight, &mut EachLane(observers), &mut NoCutoff, false).landed()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn fly_avx2<'s, S: Stepper, const L: usize, B: BatchObserver<L>, C: Cutoff<B, L>>(
    flight: Flight<'s, L>,
    observer: &mut B,
    cutoff: &mut C,
    pause: bool,
) -> Flown<'s, L> {
    fly::<S, L, B, C>(flight, observer, cutoff, pause)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn fly_avx512<'s, S: Stepper, const L: usize, B: BatchObserver<L>, C: Cutoff<B, L>>(
    flight: Flight<'s, L>,
    observer: &mut B,
    cutoff: &mut C,
    pause: bool,
) -> Flown<'s, L> {
    fly::<S, L, B, C>(flight, observer, cutoff, pause)
}

/// A batch in flight: what its lanes carry from one sample to the next.
#[derive(Debug)]
struct Flight<'s, const L: usize> {
    specs: [RolloutSpec<'s>; L],
    each: [Plant; L],
    plants: PlantLanes<L>,
    controller: FlightController<L>,
    rngs: [Xoshiro256PlusPlus; L],
    x: StateLanes<L>,
    gyro: GyroStage<L>,
    delay: DelayLine<L>,
    saturated_samples: [usize; L],
    ended: [Option<RolloutReport>; L],
    /// The next sample to fly.
    next: usize,
}

/// The gyro between the plant's body rates and the loops (spec 7d): white
/// noise and tones added, then PX4's Butterworth low-pass, per rate axis
/// and lane. The noise is drawn from each lane's own stream after the
/// case's measurement noise. Nothing at all is done for a perfect gyro
/// without a filter, so that a scenario without them flies as before.
#[derive(Debug, Clone, Copy)]
struct GyroStage<const L: usize> {
    sigma: f64,
    tones: bool,
    filter: Option<LowPass2p>,
    states: [LowPass2pState<L>; 3],
}

impl<const L: usize> GyroStage<L> {
    fn new(sensors: &Sensors, controller: &ControllerSettings, control_hz: f64) -> Self {
        Self {
            sigma: sensors.gyro_sigma(control_hz),
            tones: !sensors.gyro_tones.is_empty(),
            filter: LowPass2p::new(control_hz, controller.gyro_cutoff_hz),
            states: [LowPass2pState::default(); 3],
        }
    }

    /// The rates the loops read at time `t` from the plant's `rates`
    /// (roll, pitch, yaw; altitude's climb rate passes untouched).
    #[inline(always)]
    fn read(
        &mut self,
        rates: &mut [Lanes<L>; 4],
        t: f64,
        sensors: &Sensors,
        rngs: &mut [Xoshiro256PlusPlus; L],
    ) {
        if self.sigma > 0.0 {
            for (l, rng) in rngs.iter_mut().enumerate() {
                for rate in &mut rates[..3] {
                    let z: f64 = StandardNormal.sample(rng);
                    rate.0[l] += self.sigma * z;
                }
            }
        }
        if self.tones {
            let tone: f64 = sensors
                .gyro_tones
                .iter()
                .map(|g| g.amplitude_rad_s * (std::f64::consts::TAU * g.freq_hz * t).sin())
                .sum();
            for rate in &mut rates[..3] {
                *rate += Lanes::splat(tone);
            }
        }
        if let Some(f) = &self.filter {
            for (rate, state) in rates[..3].iter_mut().zip(&mut self.states) {
                *rate = state.apply(f, *rate);
            }
        }
    }

    /// Lane i is lane `from[i]` of `self`.
    fn gathered<const M: usize>(&self, from: &[usize; M]) -> GyroStage<M> {
        GyroStage {
            sigma: self.sigma,
            tones: self.tones,
            filter: self.filter,
            states: self.states.each_ref().map(|s| s.gathered(from)),
        }
    }
}

/// The transport delay (spec 7c): the rotor commands of the last `d`
/// samples, lane by lane, in a ring filled once, so that the motors get
/// the command of sample k - d at sample k. Empty, and a pass-through,
/// when there is no delay.
#[derive(Debug, Clone)]
struct DelayLine<const L: usize> {
    ring: Vec<[Lanes<L>; 4]>,
    next: usize,
}

impl<const L: usize> DelayLine<L> {
    /// `periods` samples of delay, the commands before the first sample
    /// `hover` (what holds the vehicle where it starts).
    fn new(periods: usize, hover: Lanes<L>) -> Self {
        Self {
            ring: vec![[hover; 4]; periods],
            next: 0,
        }
    }

    /// Takes this sample's commands and gives those the motors get now.
    #[inline(always)]
    fn pass(&mut self, command: [Lanes<L>; 4]) -> [Lanes<L>; 4] {
        let Some(slot) = self.ring.get_mut(self.next) else {
            return command;
        };
        let out = std::mem::replace(slot, command);
        self.next = (self.next + 1) % self.ring.len();
        out
    }

    /// Lane i is lane `from[i]` of `self`.
    fn gathered<const M: usize>(&self, from: &[usize; M]) -> DelayLine<M> {
        DelayLine {
            ring: self
                .ring
                .iter()
                .map(|c| c.each_ref().map(|w| w.gather(from)))
                .collect(),
            next: self.next,
        }
    }
}

impl<'s, const L: usize> Flight<'s, L> {
    /// The batch at hover, before its first sample.
    fn new(specs: &[RolloutSpec<'s>; L]) -> Self {
        let first = &specs[0];
        assert!(
            specs.iter().all(|s| s.case == first.case
                && s.sensors == first.sensors
                && s.sim == first.sim
                && s.controller == first.controller
                && s.nominal == first.nominal
                && s.gains.structure() == first.gains.structure()),
            "the rollouts of a batch share their case, settings, nominal vehicle and loop structure"
        );
        let ts = first.sim.control_period_s();
        let controller = match first.gains {
            ControlGains::Pid(_) => {
                let gains: [Gains; L] =
                    std::array::from_fn(|l| *specs[l].gains.pid().expect("checked above"));
                FlightController::lanes(&first.nominal, &gains, &first.controller, ts)
            }
            ControlGains::Cascade(_) => {
                let cascade: [CascadeGains; L] =
                    std::array::from_fn(|l| *specs[l].gains.cascade().expect("checked above"));
                FlightController::cascade_lanes(&first.nominal, &cascade, &first.controller, ts)
            }
        };
        // Each lane at its own vehicle's hover where the flight stack
        // estimates it, else at the nominal vehicle's.
        let estimated = first.controller.hover_estimator;
        let controller = match estimated {
            true => controller.with_hover_of(&specs.each_ref().map(|s| &s.plant), &first.nominal),
            false => controller,
        };
        let omega0: [f64; L] = std::array::from_fn(|l| match estimated {
            true => specs[l].plant.hover_omega_rad_s(),
            false => first.nominal.hover_omega_rad_s(),
        });
        let hover = omega0.map(Plant::hover_state);
        let delay = first.controller.delay_periods(first.sim.control_hz);
        Self {
            specs: *specs,
            each: std::array::from_fn(|l| Plant::new(&specs[l].plant)),
            plants: PlantLanes::of(&specs.each_ref().map(|s| &s.plant)),
            controller,
            rngs: std::array::from_fn(|l| Xoshiro256PlusPlus::seed_from_u64(specs[l].noise_seed)),
            x: std::array::from_fn(|i| Lanes(hover.map(|x| x[i]))),
            gyro: GyroStage::new(first.sensors, &first.controller, first.sim.control_hz),
            delay: DelayLine::new(delay, Lanes(omega0)),
            saturated_samples: [0; L],
            ended: [None; L],
            next: 0,
        }
    }
}

#[inline(always)]
fn fly<'s, S: Stepper, const L: usize, B: BatchObserver<L>, C: Cutoff<B, L>>(
    flight: Flight<'s, L>,
    observer: &mut B,
    cutoff: &mut C,
    pause: bool,
) -> Flown<'s, L> {
    let Flight {
        specs,
        each,
        plants,
        mut controller,
        mut rngs,
        mut x,
        mut gyro,
        mut delay,
        mut saturated_samples,
        mut ended,
        next,
    } = flight;
    let first = &specs[0];
    let sim = &first.sim;
    let case = first.case;
    let h = sim.control_period_s() / f64::from(sim.substeps);
    let periods = sim.periods(case.duration_s);

    // Reference schedule: (first sample, value) per axis; references start at 0.
    let mut schedule = [(usize::MAX, 0.0); 4];
    for step in &case.steps {
        schedule[step.axis.index()] = (sim.first_sample_at(step.time_s), step.value);
    }
    // An identification flight's excitation: doublets set attitude
    // references, the other kinds add to the rate setpoints.
    let excitation = case.excitation.as_ref();
    let doublets = excitation.filter(|e| !e.kind.sets_rate());
    let rate_excitation = excitation.filter(|e| e.kind.sets_rate());
    let noise_std = case.noise.std_devs();
    let noisy = case.noise.is_active();
    let t_d = case.first_disturbance_s().unwrap_or(f64::INFINITY);
    let shifts = specs.map(|s| s.disturbance_shift_s);
    let shifted_alike = shifts.iter().all(|&s| s == shifts[0]);

    let hover = Plant::hover_state(first.nominal.hover_omega_rad_s());
    let mut flying = ended.iter().filter(|e| e.is_none()).count();
    for k in next..=periods {
        let t = k as f64 / sim.control_hz;
        let diverged = divergence(&x);
        for l in 0..L {
            if let (Some(reason), None) = (diverged[l], ended[l]) {
                let status = RolloutStatus::Diverged { t_s: t, reason };
                let end = (status, k, saturated_samples[l]);
                end_lane(&mut x, &hover, l, end, &mut ended, &mut flying);
            }
        }
        if flying == 0 {
            break;
        }
        let mut reference = [0.0; 4];
        let mut reference_lanes = [Lanes::splat(0.0); 4];
        for i in 0..4 {
            if k >= schedule[i].0 {
                reference[i] = schedule[i].1;
                reference_lanes[i] = Lanes::splat(schedule[i].1);
            }
        }
        if let Some(e) = doublets {
            for &a in &e.axes {
                let r = e.reference(a, t).unwrap_or(0.0);
                reference[a.index()] = r;
                reference_lanes[a.index()] = Lanes::splat(r);
            }
        }
        let mut measured = [Lanes::splat(0.0); 4];
        for a in Axis::ALL {
            measured[a.index()] = x[a.state_index()];
        }
        if noisy {
            for (l, rng) in rngs.iter_mut().enumerate() {
                for (m, s) in measured.iter_mut().zip(noise_std) {
                    let z: f64 = StandardNormal.sample(rng);
                    m.0[l] += s * z;
                }
            }
        }
        // The body rates pass the gyro (noise, tones, low-pass: spec 7d);
        // the climb rate is read as it is.
        let mut rates = [Lanes::splat(0.0); 4];
        for a in Axis::ALL {
            rates[a.index()] = x[a.rate_state_index()];
        }
        gyro.read(&mut rates, t, first.sensors, &mut rngs);
        let control = match rate_excitation {
            None => controller.update_lanes(&reference_lanes, &measured, &rates),
            Some(e) => {
                let offset =
                    [Axis::Roll, Axis::Pitch, Axis::Yaw].map(|a| Lanes::splat(e.rate_offset(a, t)));
                controller.update_offset_lanes(&reference_lanes, &measured, &rates, Some(&offset))
            }
        };
        let mut flying_lanes = [false; L];
        for l in 0..L {
            flying_lanes[l] = ended[l].is_none();
            saturated_samples[l] += usize::from(control.saturated[l] & flying_lanes[l]);
        }
        observer.observe(&BatchSample {
            k,
            t,
            state: &x,
            reference: &reference,
            control: &control,
            flying: &flying_lanes,
        });
        let check = C::ACTIVE && k % C::EVERY == 0 && k < periods;
        if check {
            let cut = cutoff.cut(observer, &flying_lanes, &saturated_samples);
            for l in (0..L).filter(|&l| cut[l] && flying_lanes[l]) {
                let end = (
                    RolloutStatus::CutShort { t_s: t },
                    k + 1,
                    saturated_samples[l],
                );
                end_lane(&mut x, &hover, l, end, &mut ended, &mut flying);
            }
            if flying == 0 {
                break;
            }
        }
        if k == periods {
            break;
        }
        let omega_cmd = delay.pass(control.omega_cmd);
        for j in 0..sim.substeps {
            // Disturbances change only on integrator steps, so RK4 never
            // straddles their edges.
            let tj = t + f64::from(j) * h;
            let ext = if shifted_alike {
                case.external_shifted(tj, t_d, shifts[0]).splat()
            } else {
                external_lanes(case, tj, t_d, &shifts)
            };
            S::step(&plants, &each, &mut x, h, &omega_cmd, &ext);
        }
        if check && pause && cutoff.narrows(&ended.map(|e| e.is_none())) {
            return Flown::Paused(Paused(Box::new(Flight {
                specs,
                each,
                plants,
                controller,
                rngs,
                x,
                gyro,
                delay,
                saturated_samples,
                ended,
                next: k + 1,
            })));
        }
    }
    Flown::Landed(std::array::from_fn(|l| {
        ended[l].unwrap_or(RolloutReport {
            status: RolloutStatus::Completed,
            samples: periods + 1,
            saturated_samples: saturated_samples[l],
        })
    }))
}

/// The loads on each lane at `t`, lane l's later disturbances moved by
/// `shifts[l]`.
#[inline(always)]
fn external_lanes<const L: usize>(
    case: &Case,
    t: f64,
    t_d: f64,
    shifts: &[f64; L],
) -> External<Lanes<L>> {
    let mut ext = External::default().splat();
    for (l, &shift) in shifts.iter().enumerate() {
        let lane = case.external_shifted(t, t_d, shift);
        for i in 0..3 {
            ext.force_n[i].0[l] = lane.force_n[i];
            ext.torque_n_m[i].0[l] = lane.torque_n_m[i];
        }
    }
    ext
}

/// Ends lane `l` with (status, samples, saturated samples) and parks it at
/// hover, so that it costs the lanes still flying nothing.
#[inline(always)]
fn end_lane<const L: usize>(
    x: &mut StateLanes<L>,
    hover: &State,
    l: usize,
    (status, samples, saturated_samples): (RolloutStatus, usize, usize),
    ended: &mut [Option<RolloutReport>; L],
    flying: &mut usize,
) {
    ended[l] = Some(RolloutReport {
        status,
        samples,
        saturated_samples,
    });
    *flying -= 1;
    for i in 0..STATE_LEN {
        x[i].0[l] = hover[i];
    }
}

/// Why the vehicle of each lane of `x` counts as diverged, if it does (spec
/// section 3): a state non-finite, else roll or pitch past 90 deg, else
/// beyond the 10 km sphere. Plain loops over the lanes, so that they stay
/// in the vector unit's code (`array::from_fn`'s closure is not always
/// inlined).
#[inline(always)]
fn divergence<const L: usize>(x: &StateLanes<L>) -> [Option<Divergence>; L] {
    let half_pi = std::f64::consts::FRAC_PI_2;
    let (mut non_finite, mut flipped, mut flew) = ([false; L], [false; L], [false; L]);
    for v in x {
        for (n, v) in non_finite.iter_mut().zip(v.0) {
            *n |= !v.is_finite();
        }
    }
    for l in 0..L {
        let (px, py, pz) = (x[idx::X].0[l], x[idx::Y].0[l], x[idx::Z].0[l]);
        flipped[l] = (x[idx::PHI].0[l].abs() > half_pi) | (x[idx::THETA].0[l].abs() > half_pi);
        flew[l] = (px.powi(2) + py.powi(2) + pz.powi(2)).sqrt() > DIVERGED_DISTANCE_M;
    }
    let mut reasons = [None; L];
    if (0..L).any(|l| non_finite[l] | flipped[l] | flew[l]) {
        for (l, reason) in reasons.iter_mut().enumerate() {
            *reason = [
                (non_finite[l], Divergence::NonFinite),
                (flipped[l], Divergence::Flipped),
                (flew[l], Divergence::FlewAway),
            ]
            .into_iter()
            .find_map(|(hit, why)| hit.then_some(why));
        }
    }
    reasons
}

/// One recorded sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryRow {
    /// Time [s].
    pub t: f64,
    /// Plant state.
    pub state: State,
    /// References, indexed by [`Axis::index`].
    pub reference: [f64; 4],
    /// Commanded generalised forces U1c..U4c.
    pub commanded: [f64; 4],
    /// Loop outputs, indexed by [`Axis::index`].
    pub loop_output: [f64; 4],
}

impl TrajectoryRow {
    /// Its values in the order of [`Trajectory::CSV_HEADER`]'s columns: t,
    /// the state, the references, the commands, the rotation matrix row by
    /// row.
    pub fn csv_values(&self) -> impl Iterator<Item = f64> + '_ {
        let r = crate::dynamics::rotation_matrix(
            self.state[idx::PHI],
            self.state[idx::THETA],
            self.state[idx::PSI],
        );
        std::iter::once(self.t)
            .chain(self.state.iter().copied())
            .chain(self.reference)
            .chain(self.commanded)
            .chain((0..9).map(move |k| r[(k / 3, k % 3)]))
    }
}

/// An observer that keeps every sample (or every `stride`-th, and the
/// last: [`Trajectory::every`]), its buffer reserved once and reused.
#[derive(Debug, Clone, Default)]
pub struct Trajectory {
    /// The samples, in time order.
    pub rows: Vec<TrajectoryRow>,
    /// Keep every this many samples (0 and 1: all of them).
    stride: usize,
    /// Samples seen since the last [`Trajectory::reset`].
    seen: usize,
    /// The index of the case's last sample, kept whatever the stride.
    last: usize,
}

impl Trajectory {
    /// A trajectory that keeps sample 0, every `stride`-th after it and
    /// the case's last (a picture's worth of a long case, in bounded memory).
    pub fn every(stride: usize) -> Self {
        Trajectory {
            stride,
            ..Trajectory::default()
        }
    }

    /// The stride that keeps at most about `rows` of a case of `samples`
    /// samples (1 when all of them fit).
    pub fn stride_for(samples: usize, rows: usize) -> usize {
        samples.div_ceil(rows.max(1)).max(1)
    }

    /// Empties the buffer and reserves room for a case of `samples` samples
    /// (at most a million up front; a longer case grows the buffer as it goes).
    pub fn reset(&mut self, samples: usize) {
        self.rows.clear();
        self.seen = 0;
        self.last = samples.saturating_sub(1);
        let kept = samples.div_ceil(self.stride.max(1)) + 1;
        self.rows.reserve(kept.min(1 << 20));
    }

    /// The CSV header of spec section 6, plus the rotation matrix of eq. 1 (r11..r33).
    pub const CSV_HEADER: &'static str = "t,x,y,z,vx,vy,vz,roll,pitch,yaw,roll_rate,pitch_rate,yaw_rate,\
         omega1,omega2,omega3,omega4,ref_roll,ref_pitch,ref_yaw,ref_altitude,u1,u2,u3,u4,\
         r11,r12,r13,r21,r22,r23,r31,r32,r33";

    /// Writes the trajectory CSV: the header, then one row per control sample.
    pub fn write_csv(&self, mut out: impl std::io::Write) -> std::io::Result<()> {
        writeln!(out, "{}", Self::CSV_HEADER)?;
        for row in &self.rows {
            for (k, v) in row.csv_values().enumerate() {
                let sep = if k == 0 { "" } else { "," };
                write!(out, "{sep}{}", Num(v))?;
            }
            writeln!(out)?;
        }
        Ok(())
    }
}

/// A number in its shortest round-trip form, in exponent notation when tiny
/// or huge (Rust's plain `{}` would spell out every leading zero).
struct Num(f64);

impl std::fmt::Display for Num {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let a = self.0.abs();
        if a == 0.0 || (1e-4..1e15).contains(&a) || !a.is_finite() {
            write!(f, "{}", self.0)
        } else {
            write!(f, "{:e}", self.0)
        }
    }
}

impl Observer for Trajectory {
    fn observe(&mut self, s: &Sample<'_>) {
        let k = self.seen;
        self.seen += 1;
        if self.stride > 1 && !k.is_multiple_of(self.stride) && k != self.last {
            return;
        }
        self.rows.push(TrajectoryRow {
            t: s.t,
            state: *s.state,
            reference: *s.reference,
            commanded: s.control.commanded,
            loop_output: s.control.loop_output,
        });
    }
}

const _: () = assert!(STATE_LEN == 16);
