//! What identification reads from a log (spec 8): the logged rate, the
//! normalised torque setpoint, the rate setpoint and whether the vehicle
//! is landed, put on the rate topic's time base, and the parameters that
//! name the filters and the gains. Each series is checked for its rate,
//! since PX4's default logging profile writes these topics at 50 Hz,
//! too slow to see a rate loop.

use quadtune_sim::Axis;
use quadtune_ulog::{Log, Topic};

use crate::Refusal;

/// Topics logged slower than this are refused [Hz].
pub const MIN_RATE_HZ: f64 = 100.0;

/// Topics whose median period is shorter than this rate's are refused
/// [Hz]: no flight controller logs above 100 kHz, and a period of 0 is a
/// log whose timestamps do not advance.
pub const MAX_RATE_HZ: f64 = 100_000.0;

/// Most samples read from one topic: an hour at 8 kHz.
pub const MAX_SAMPLES: usize = 28_800_000;

/// What to log instead, for a refusal about rates or topics.
pub const LOG_ADVICE: &str = "log at the loop rate with SDLOG_PROFILE's system-identification bit (or the high-rate bit) set";

/// The series on one time base.
#[derive(Debug, Clone, Default)]
pub struct Series {
    /// Sample times [s] from the log's first rate sample.
    pub t: Vec<f64>,
    /// The log's rate [Hz] (of the rate topic: the median period's).
    pub rate_hz: f64,
    /// Logged body rates [rad/s], roll, pitch, yaw.
    pub rate: [Vec<f64>; 3],
    /// Normalised torque setpoints, roll, pitch, yaw.
    pub torque: [Vec<f64>; 3],
    /// Rate setpoints [rad/s], where the log has them.
    pub rate_setpoint: Option<[Vec<f64>; 3]>,
    /// Whether each sample is airborne (all, where the log does not say).
    pub airborne: Vec<bool>,
    /// Whether the allocator delivered the torque setpoint
    /// (`control_allocator_status.torque_setpoint_achieved`; all, where the
    /// log does not say): where it did not, the torque the plant felt is
    /// not the one logged.
    pub achieved: Vec<bool>,
    /// Which topics were read, for the report.
    pub topics: Vec<String>,
    /// Where the log has a gap longer than three periods: the index of
    /// the sample after it.
    pub gaps: Vec<usize>,
    /// The fields read that hold non-finite samples (NaN or infinite):
    /// no window holds one, and no fit runs over one.
    pub non_finite: Vec<NonFinite>,
}

/// A field with non-finite samples.
#[derive(Debug, Clone, PartialEq)]
pub struct NonFinite {
    /// `topic.field`.
    pub field: String,
    /// How many.
    pub count: usize,
    /// When the first is [s from the log's first rate sample].
    pub first_s: f64,
}

/// The [`NonFinite`] of `values` (at `stamps`, from `t0`), if any.
fn non_finite(topic: &Topic, name: &str, values: &[f64], t0: u64) -> Option<NonFinite> {
    let first = values.iter().position(|v| !v.is_finite())?;
    Some(NonFinite {
        field: format!("{}.{name}", topic.name),
        count: values.iter().filter(|v| !v.is_finite()).count(),
        first_s: topic
            .timestamps()
            .get(first)
            .map_or(0.0, |&s| s.saturating_sub(t0) as f64 * 1e-6),
    })
}

fn first_of<'a>(log: &'a Log, names: &[&'a str], fields: &[&str]) -> Option<&'a Topic> {
    names.iter().find_map(|n| {
        log.topics_named(n)
            .find(|t| !t.is_empty() && fields.iter().all(|f| t.has_field(f)))
    })
}

/// The median sample rate of `t` [Hz] (microsecond timestamps).
fn rate_hz(t: &[u64]) -> f64 {
    let mut dt: Vec<u64> = t.windows(2).map(|w| w[1].saturating_sub(w[0])).collect();
    if dt.is_empty() {
        return 0.0;
    }
    let mid = dt.len() / 2;
    let (_, median, _) = dt.select_nth_unstable(mid);
    if *median == 0 {
        return f64::INFINITY;
    }
    1e6 / *median as f64
}

/// Reads the series of `log`, or the reason it cannot.
pub fn read(log: &Log) -> Result<Series, Refusal> {
    let rate_fields = ["xyz[0]", "xyz[1]", "xyz[2]"];
    let gyro_fields = ["gyro_rad[0]", "gyro_rad[1]", "gyro_rad[2]"];
    let (rate_topic, rate_names) = match first_of(log, &["vehicle_angular_velocity"], &rate_fields)
    {
        Some(t) => (t, rate_fields),
        None => match first_of(log, &["sensor_combined"], &gyro_fields) {
            Some(t) => (t, gyro_fields),
            None => {
                return Err(Refusal::MissingTopic {
                    what: "body rate (vehicle_angular_velocity, or sensor_combined.gyro_rad)",
                });
            }
        },
    };
    let torque_fields = ["xyz[0]", "xyz[1]", "xyz[2]"];
    let control_fields = ["control[0]", "control[1]", "control[2]"];
    let (torque_topic, torque_names) = match first_of(
        log,
        &["vehicle_torque_setpoint"],
        &torque_fields,
    ) {
        Some(t) => (t, torque_fields),
        None => match first_of(log, &["actuator_controls_0"], &control_fields) {
            Some(t) => (t, control_fields),
            None => {
                return Err(Refusal::MissingTopic {
                    what: "torque setpoint (vehicle_torque_setpoint, or actuator_controls_0 before PX4 1.14)",
                });
            }
        },
    };
    for topic in [rate_topic, torque_topic] {
        if topic.len() > MAX_SAMPLES {
            return Err(Refusal::TooLong {
                topic: topic.name.clone(),
                samples: topic.len(),
            });
        }
        let hz = rate_hz(topic.timestamps());
        if topic.len() < 2 || hz < MIN_RATE_HZ {
            return Err(Refusal::SlowTopic {
                topic: topic.name.clone(),
                rate_hz: hz,
            });
        }
        if hz > MAX_RATE_HZ {
            return Err(Refusal::Timestamps {
                topic: topic.name.clone(),
            });
        }
    }
    let stamps = rate_topic.timestamps();
    let hz = rate_hz(stamps);
    let t0 = stamps[0];
    let t: Vec<f64> = stamps
        .iter()
        .map(|&s| s.saturating_sub(t0) as f64 * 1e-6)
        .collect();
    let column = |topic: &Topic, name: &str| topic.field(name).unwrap_or_default();
    let mut non_finite_fields = Vec::new();
    let mut checked = |topic: &Topic, name: &str| {
        let v = column(topic, name);
        non_finite_fields.extend(non_finite(topic, name, &v, t0));
        v
    };
    let rate = rate_names.map(|n| checked(rate_topic, n));
    // Each other topic is held from its own stamps onto the rate's: the
    // latest sample at or before each rate sample.
    let torque =
        torque_names.map(|n| hold(torque_topic.timestamps(), &checked(torque_topic, n), stamps));
    let setpoint = first_of(log, &["vehicle_rates_setpoint"], &["roll", "pitch", "yaw"]);
    let rate_setpoint = setpoint
        .map(|s| ["roll", "pitch", "yaw"].map(|n| hold(s.timestamps(), &checked(s, n), stamps)));
    let held = |topic: &Topic, name: &str| -> Vec<f64> {
        hold(topic.timestamps(), &column(topic, name), stamps)
    };
    let land = first_of(log, &["vehicle_land_detected"], &["landed"]);
    let airborne = match land {
        Some(l) => held(l, "landed").iter().map(|&x| x == 0.0).collect(),
        None => vec![true; stamps.len()],
    };
    let allocator = first_of(
        log,
        &["control_allocator_status"],
        &["torque_setpoint_achieved"],
    );
    let achieved = match allocator {
        Some(a) => held(a, "torque_setpoint_achieved")
            .iter()
            .map(|&x| x != 0.0)
            .collect(),
        None => vec![true; stamps.len()],
    };
    let period = 1e6 / hz;
    let gaps = stamps
        .windows(2)
        .enumerate()
        .filter(|(_, w)| w[1].saturating_sub(w[0]) as f64 > 3.0 * period)
        .map(|(i, _)| i + 1)
        .collect();
    let mut topics = vec![rate_topic.name.clone(), torque_topic.name.clone()];
    topics.extend(setpoint.map(|s| s.name.clone()));
    topics.extend(land.map(|l| l.name.clone()));
    topics.extend(allocator.map(|a| a.name.clone()));
    Ok(Series {
        t,
        rate_hz: hz,
        rate,
        torque,
        rate_setpoint,
        airborne,
        achieved,
        topics,
        gaps,
        non_finite: non_finite_fields,
    })
}

/// `values` (at `from`) held onto `to`: NaN before the first sample.
fn hold(from: &[u64], values: &[f64], to: &[u64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(to.len());
    let mut j = 0;
    for &t in to {
        while j + 1 < from.len().min(values.len()) && from[j + 1] <= t {
            j += 1;
        }
        out.push(match from.get(j) {
            Some(&s) if s <= t => values.get(j).copied().unwrap_or(f64::NAN),
            _ => f64::NAN,
        });
    }
    out
}

impl Series {
    /// The index of `axis` in the per-axis arrays (None for altitude).
    pub fn slot(axis: Axis) -> Option<usize> {
        match axis {
            Axis::Roll => Some(0),
            Axis::Pitch => Some(1),
            Axis::Yaw => Some(2),
            Axis::Altitude => None,
        }
    }

    /// The period [s].
    pub fn ts(&self) -> f64 {
        1.0 / self.rate_hz
    }
}
