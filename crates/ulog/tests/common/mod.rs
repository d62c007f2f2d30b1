//! What the tests share: the sample logs, a log made by the Writer, and a
//! walk over a log's message boundaries.

#![allow(dead_code)]

use std::path::PathBuf;

use quadtune_ulog::Writer;

pub fn data_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/ulog")
}

pub fn sample(name: &str) -> Vec<u8> {
    std::fs::read(data_dir().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Offsets of every message header from the end of the file header, and
/// the end of the last whole message. Valid for a log without corruption.
pub fn boundaries(bytes: &[u8]) -> Vec<usize> {
    let mut out = Vec::new();
    let mut pos = 16;
    while pos + 3 <= bytes.len() {
        out.push(pos);
        let size = usize::from(u16::from_le_bytes([bytes[pos], bytes[pos + 1]]));
        pos += 3 + size;
    }
    out.push(pos.min(bytes.len()));
    out
}

/// The type byte of each message at `boundaries`.
pub fn message_types(bytes: &[u8]) -> Vec<(usize, u8)> {
    boundaries(bytes)
        .into_iter()
        .filter(|&b| b + 3 <= bytes.len())
        .map(|b| (b, bytes[b + 2]))
        .collect()
}

/// A log with nested formats, arrays, padding, two instances of a topic,
/// parameters set and changed, a dropout, logged strings and sync marks.
pub fn writer_log() -> Vec<u8> {
    let mut w = Writer::new(5_000);
    w.info("sys_name", "PX4");
    w.info("ver_hw", "TEST_BOARD");
    w.param_f32("MC_ROLLRATE_P", 0.15);
    w.param_i32("SYS_AUTOSTART", 4001);
    w.format("vec3", "float x;float y;float z").unwrap();
    w.format("wheel", "uint16_t rpm;int8_t temp;uint8_t[1] _padding0")
        .unwrap();
    w.format(
        "rover",
        "uint64_t timestamp;vec3 pos;wheel[2] wheels;bool armed;char[2] tag;double d;uint8_t[3] _padding0",
    )
    .unwrap();
    w.format(
        "sensor_gyro",
        "uint64_t timestamp;float[3] xyz;uint8_t[4] _padding0",
    )
    .unwrap();
    let rover = w.add_topic("rover", 0).unwrap();
    let g0 = w.add_topic("sensor_gyro", 0).unwrap();
    let g1 = w.add_topic("sensor_gyro", 1).unwrap();
    for i in 0..40u32 {
        let t = 10_000.0 + 1_000.0 * f64::from(i);
        let x = f64::from(i);
        w.data(g0, &[t, x * 0.5, -x, 1.0]).unwrap();
        w.data(g1, &[t + 10.0, x, x, x]).unwrap();
        if i % 4 == 0 {
            let v = [
                t,
                x,
                x + 1.0,
                x + 2.0,
                100.0 + x,
                -3.0,
                200.0,
                4.0,
                1.0,
                65.0,
                66.0,
                x * 0.25,
            ];
            w.data(rover, &v).unwrap();
        }
        if i % 10 == 9 {
            w.sync();
        }
        if i == 20 {
            w.param_change_f32("MC_ROLLRATE_P", 0.2);
            w.dropout(35);
            w.log_message(b'6', t as u64, "halfway");
        }
    }
    w.log_message_tagged(b'4', 7, 60_000, "tagged at the end");
    w.finish()
}
