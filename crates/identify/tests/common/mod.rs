//! Edits of a ULog's bytes the way real logs break: a sample's field
//! overwritten (NaN, inf, a flipped sign), a parameter's value
//! overwritten, data messages dropped or duplicated. The walk is the
//! format's own framing (a 16-byte header, then messages of a u16 size,
//! a type byte and the payload), independent of the crate's reader.

#![allow(dead_code)]

use quadtune_identify::Identification;
use quadtune_sim::{PlantFile, x500_scenario};

/// A data message: its topic's name, the sample's index in that topic,
/// and the byte range of the whole message.
#[derive(Debug, Clone)]
pub struct DataMessage {
    pub topic: String,
    pub index: usize,
    pub start: usize,
    pub end: usize,
}

/// Every message: (type, payload start, payload end).
fn messages(log: &[u8]) -> Vec<(u8, usize, usize)> {
    let mut out = Vec::new();
    let mut at = 16;
    while at + 3 <= log.len() {
        let size = u16::from_le_bytes([log[at], log[at + 1]]) as usize;
        let (start, end) = (at + 3, at + 3 + size);
        if end > log.len() {
            break;
        }
        out.push((log[at + 2], start, end));
        at = end;
    }
    out
}

/// The data messages of `log`, in order.
pub fn data_messages(log: &[u8]) -> Vec<DataMessage> {
    let mut names = std::collections::HashMap::new();
    let mut counts: std::collections::HashMap<String, usize> = Default::default();
    let mut out = Vec::new();
    for (kind, start, end) in messages(log) {
        match kind {
            b'A' => {
                let id = u16::from_le_bytes([log[start + 1], log[start + 2]]);
                let name = String::from_utf8_lossy(&log[start + 3..end]).into_owned();
                names.insert(id, name);
            }
            b'D' => {
                let id = u16::from_le_bytes([log[start], log[start + 1]]);
                let topic = names.get(&id).cloned().unwrap_or_default();
                let c = counts.entry(topic.clone()).or_default();
                out.push(DataMessage {
                    topic,
                    index: *c,
                    start: start - 3,
                    end,
                });
                *c += 1;
            }
            _ => {}
        }
    }
    out
}

/// The byte offset of f32 field `field` (counted in 4-byte words after
/// the timestamps of `stamps` u64s) of sample `index` of `topic`.
pub fn f32_at(log: &[u8], topic: &str, index: usize, stamps: usize, field: usize) -> usize {
    let m = data_messages(log)
        .into_iter()
        .find(|m| m.topic == topic && m.index == index)
        .unwrap_or_else(|| panic!("{topic}[{index}] is not in the log"));
    m.start + 3 + 2 + 8 * stamps + 4 * field
}

/// Overwrites the f32 at `at`.
pub fn set_f32(log: &mut [u8], at: usize, v: f32) {
    log[at..at + 4].copy_from_slice(&v.to_le_bytes());
}

/// Reads the f32 at `at`.
pub fn get_f32(log: &[u8], at: usize) -> f32 {
    f32::from_le_bytes(log[at..at + 4].try_into().unwrap())
}

/// `vehicle_torque_setpoint.xyz[axis]` of sample `index` (two u64 stamps).
pub fn torque_at(log: &[u8], index: usize, axis: usize) -> usize {
    f32_at(log, "vehicle_torque_setpoint", index, 2, axis)
}

/// Negates `vehicle_torque_setpoint.xyz[axis]` in every sample.
pub fn negate_torque(log: &mut [u8], axis: usize) {
    for m in data_messages(log)
        .into_iter()
        .filter(|m| m.topic == "vehicle_torque_setpoint")
    {
        let at = m.start + 3 + 2 + 16 + 4 * axis;
        let v = get_f32(log, at);
        set_f32(log, at, -v);
    }
}

/// Sets the float parameter `name` in the definitions to `v`; false
/// where the log has no such parameter.
pub fn set_param(log: &mut [u8], name: &str, v: f32) -> bool {
    let key = format!("float {name}");
    for (kind, start, end) in messages(log) {
        if kind == b'P' {
            let len = log[start] as usize;
            if &log[start + 1..start + 1 + len] == key.as_bytes() {
                assert_eq!(end - (start + 1 + len), 4);
                set_f32(log, start + 1 + len, v);
                return true;
            }
        }
    }
    false
}

/// `log` without the data messages `drop` (indices into
/// [`data_messages`]) and with those of `twice` written twice.
pub fn rewrite(log: &[u8], drop: &[usize], twice: &[usize]) -> Vec<u8> {
    let data = data_messages(log);
    let mut out = Vec::with_capacity(log.len());
    let mut at = 0;
    for (j, m) in data.iter().enumerate() {
        out.extend_from_slice(&log[at..m.start]);
        if !drop.contains(&j) {
            out.extend_from_slice(&log[m.start..m.end]);
            if twice.contains(&j) {
                out.extend_from_slice(&log[m.start..m.end]);
            }
        }
        at = m.end;
    }
    out.extend_from_slice(&log[at..]);
    out
}

/// Every invariant a plant identify returns must hold: each trusted axis
/// has finite E, tau_m, T_d, fit and replay fit, a fit of at least 60 %;
/// the file passes the plant file's own validation, reads back through
/// `PlantFile::from_file` as `optimize --plant` reads it, and where an
/// axis is trusted the x500 flies it.
pub fn assert_flyable(found: &Identification, what: &str) {
    let p = &found.plant;
    for (axis, a) in [
        ("roll", &p.axes.roll),
        ("pitch", &p.axes.pitch),
        ("yaw", &p.axes.yaw),
    ] {
        if a.trusted {
            let figures = [
                a.effectiveness_rad_s2,
                a.motor_time_constant_s,
                a.delay_s,
                a.fit_pct,
                a.replay_fit_pct,
            ];
            assert!(
                figures.iter().all(|f| f.is_some_and(f64::is_finite)),
                "{what}: trusted {axis} without every figure: {a:?}"
            );
            assert!(a.fit_pct.unwrap() >= 60.0, "{what}: {axis} {a:?}");
        } else {
            assert!(a.reason.is_some(), "{what}: untrusted {axis} says why");
        }
    }
    let problems = p.problems();
    assert!(problems.is_empty(), "{what}: {:?}", problems.0);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("plant.json");
    std::fs::write(&path, serde_json::to_string_pretty(p).unwrap()).unwrap();
    let back = PlantFile::from_file(&path).unwrap_or_else(|e| panic!("{what}: {e}"));
    assert_eq!(&back, p, "{what}: the file reads back as written");
    if [&p.axes.roll, &p.axes.pitch, &p.axes.yaw]
        .iter()
        .any(|a| a.trusted)
    {
        x500_scenario()
            .with_plant(&back)
            .unwrap_or_else(|e| panic!("{what}: the x500 cannot fly it: {e:?}"));
    }
}
