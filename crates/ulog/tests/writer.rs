//! The Writer's logs read back value for value.

mod common;

use quadtune_ulog::{Error, Log, ParamValue, Value, Writer};

#[test]
fn round_trip_of_every_kind_of_message() {
    let bytes = common::writer_log();
    let log = Log::read(&bytes).unwrap();
    assert_eq!(log.version, 1);
    assert_eq!(log.start_timestamp_us, 5_000);
    assert!(!log.appended_data);
    assert!(log.truncated.is_none() && log.corrupt.is_empty(), "{log:?}");
    assert_eq!(log.info_str("sys_name"), Some("PX4"));
    assert_eq!(log.info_str("ver_hw"), Some("TEST_BOARD"));

    // Formats: sizes with nesting and padding.
    assert_eq!(log.formats["vec3"].size, 12);
    assert_eq!(log.formats["wheel"].size, 4);
    assert_eq!(log.formats["rover"].size, 8 + 12 + 2 * 4 + 1 + 2 + 8 + 3);
    assert_eq!(log.formats["sensor_gyro"].size, 24);
    let wheel = &log.formats["wheel"].fields;
    assert_eq!(wheel[2].name, "_padding0");
    assert_eq!(wheel[2].array_len, Some(1));

    // Two instances of one topic, by multi_id.
    let names: Vec<(&str, u8, usize)> = log
        .topics
        .iter()
        .map(|t| (t.name.as_str(), t.multi_id, t.len()))
        .collect();
    assert_eq!(
        names,
        [
            ("rover", 0, 10),
            ("sensor_gyro", 0, 40),
            ("sensor_gyro", 1, 40)
        ]
    );
    assert_eq!(log.topics_named("sensor_gyro").count(), 2);
    let g0 = log.topic("sensor_gyro", 0).unwrap();
    let g1 = log.topic("sensor_gyro", 1).unwrap();
    let fields: Vec<&str> = g0.field_names().collect();
    assert_eq!(fields, ["timestamp", "xyz[0]", "xyz[1]", "xyz[2]"]);
    let t: Vec<u64> = (0..40).map(|i| 10_000 + 1_000 * i).collect();
    assert_eq!(g0.timestamps(), &t[..]);
    let x: Vec<f64> = (0..40).map(f64::from).collect();
    assert_eq!(
        g0.field("xyz[0]").unwrap(),
        x.iter().map(|v| v * 0.5).collect::<Vec<_>>()
    );
    assert_eq!(
        g0.field("xyz[1]").unwrap(),
        x.iter().map(|v| -v).collect::<Vec<_>>()
    );
    assert_eq!(g0.field("xyz[2]").unwrap(), vec![1.0; 40]);
    assert_eq!(g1.field("xyz[2]").unwrap(), x);
    assert_eq!(g1.timestamps()[0], 10_010);

    // Nested and arrays of nested, flattened as pyulog names them.
    let rover = log.topic("rover", 0).unwrap();
    let fields: Vec<&str> = rover.field_names().collect();
    assert_eq!(
        fields,
        [
            "timestamp",
            "pos.x",
            "pos.y",
            "pos.z",
            "wheels[0].rpm",
            "wheels[0].temp",
            "wheels[1].rpm",
            "wheels[1].temp",
            "armed",
            "tag[0]",
            "tag[1]",
            "d"
        ]
    );
    assert!(!rover.has_field("wheels[0]._padding0[0]"));
    let xs: Vec<f64> = (0..10).map(|k| f64::from(4 * k)).collect();
    let col = |name: &str| rover.field(name).unwrap();
    assert_eq!(col("pos.x"), xs);
    assert_eq!(col("pos.z"), xs.iter().map(|v| v + 2.0).collect::<Vec<_>>());
    assert_eq!(
        col("wheels[0].rpm"),
        xs.iter().map(|v| 100.0 + v).collect::<Vec<_>>()
    );
    assert_eq!(col("wheels[0].temp"), vec![-3.0; 10]);
    assert_eq!(col("wheels[1].rpm"), vec![200.0; 10]);
    assert_eq!(col("wheels[1].temp"), vec![4.0; 10]);
    assert_eq!(col("armed"), vec![1.0; 10]);
    assert_eq!(col("tag[0]"), vec![65.0; 10]);
    assert_eq!(col("tag[1]"), vec![66.0; 10]);
    assert_eq!(col("d"), xs.iter().map(|v| v * 0.25).collect::<Vec<_>>());

    // Parameters: initial, and the change stamped with the last data
    // timestamp before it (sample 20's, 30_010 on instance 1).
    assert_eq!(log.param("MC_ROLLRATE_P"), Some(f64::from(0.15f32)));
    assert_eq!(log.initial_params["SYS_AUTOSTART"], ParamValue::Int32(4001));
    assert_eq!(log.changed_params.len(), 1);
    let change = &log.changed_params[0];
    assert_eq!(change.timestamp_us, 30_010);
    assert_eq!(
        log.param_at("MC_ROLLRATE_P", 30_009),
        Some(f64::from(0.15f32))
    );
    assert_eq!(
        log.param_at("MC_ROLLRATE_P", 30_010),
        Some(f64::from(0.2f32))
    );
    assert_eq!(
        log.param_at("MC_ROLLRATE_P", u64::MAX),
        Some(f64::from(0.2f32))
    );
    assert_eq!(log.param_at("SYS_AUTOSTART", 50_000), Some(4001.0));
    assert_eq!(log.param_at("NO_SUCH", 50_000), None);

    // Dropout and logged strings.
    assert_eq!(log.dropouts.len(), 1);
    assert_eq!(log.dropouts[0].timestamp_us, 30_010);
    assert_eq!(log.dropouts[0].duration_ms, 35);
    assert_eq!(log.messages.len(), 2);
    assert_eq!(log.messages[0].text, "halfway");
    assert_eq!(log.messages[0].level, b'6');
    assert_eq!(log.messages[0].timestamp_us, 30_000);
    assert_eq!(log.messages[0].tag, None);
    assert_eq!(log.messages[1].tag, Some(7));
    assert_eq!(log.messages[1].text, "tagged at the end");
}

#[test]
fn trailing_padding_is_left_out_of_data_messages() {
    // PX4's logger leaves out trailing padding; so does the Writer, and
    // the reader takes the shorter payload as a whole sample.
    let bytes = common::writer_log();
    let log = Log::read(&bytes).unwrap();
    let mut sizes = Vec::new();
    for (at, ty) in common::message_types(&bytes) {
        if ty == b'D' {
            sizes.push(usize::from(u16::from_le_bytes([bytes[at], bytes[at + 1]])) - 2);
        }
    }
    // sensor_gyro is 24 bytes with 4 of trailing padding; rover 42 with 3.
    assert!(sizes.iter().all(|&s| s == 20 || s == 39), "{sizes:?}");
    assert!(log.formats["sensor_gyro"].size > 20);

    // A full-size payload (padding written) is a whole sample too.
    let mut w = Writer::new(0);
    w.format("t", "uint64_t timestamp;uint8_t v;uint8_t[7] _padding0")
        .unwrap();
    let id = w.add_topic("t", 0).unwrap();
    w.data(id, &[1.0, 2.0]).unwrap();
    let mut bytes = w.finish();
    let at = bytes.len() - (3 + 2 + 9);
    assert_eq!(bytes[at + 2], b'D');
    bytes[at..at + 2].copy_from_slice(&(2u16 + 16).to_le_bytes());
    bytes.extend_from_slice(&[0; 7]);
    let log = Log::read(&bytes).unwrap();
    assert!(log.corrupt.is_empty(), "{:?}", log.corrupt);
    assert_eq!(log.topics[0].field("v"), Some(vec![2.0]));
}

#[test]
fn multi_info_pieces_join_and_defaults_read_back() {
    let mut w = Writer::new(0);
    w.multi_info("boot_console_output", "first ", false);
    w.multi_info("boot_console_output", "second", true);
    w.multi_info("boot_console_output", "another set", false);
    w.default_param(0b11, "MC_ROLLRATE_P", ParamValue::Float(0.15));
    w.default_param(0b01, "SYS_AUTOSTART", ParamValue::Int32(0));
    let log = Log::read(&w.finish()).unwrap();
    assert_eq!(
        log.multi_info["boot_console_output"],
        [
            Value::Str("first second".into()),
            Value::Str("another set".into())
        ]
    );
    assert_eq!(log.default_params.len(), 2);
    assert_eq!(log.default_params[0].default_types, 0b11);
    assert_eq!(log.default_params[1].value, ParamValue::Int32(0));
    // The compat flag for default parameters is set.
    assert_eq!(log.compat_flags[0] & 1, 1);
}

#[test]
fn writer_refuses_what_a_log_cannot_hold() {
    let mut w = Writer::new(0);
    let err = w.format("a", "uint64_t timestamp;missing m").unwrap_err();
    assert_eq!(
        err.to_string(),
        "format 'a': field type 'missing' is not defined"
    );
    let err = w
        .format("self_ref", "uint64_t timestamp;self_ref inner")
        .unwrap_err();
    assert!(
        matches!(&err, Error::Format { format, .. } if format == "self_ref"),
        "{err}"
    );
    assert!(err.to_string().contains("contain itself"), "{err}");
    let err = w
        .format("huge", "uint64_t timestamp;float[1000000000] x")
        .unwrap_err();
    assert!(err.to_string().starts_with("format 'huge': "), "{err}");
    assert!(w.format("zero", "uint64_t timestamp;float[0] x").is_err());
    assert!(w.format("float", "uint64_t timestamp").is_err());
    assert!(w.format("nofields", "").is_err());
    assert!(w.format("a:b", "uint64_t timestamp").is_err());
    assert!(w.format("bad", "uint64_t").is_err());

    w.format("no_ts", "float x").unwrap();
    assert!(w.format("no_ts", "float y").is_err(), "defined twice");
    let err = w.add_topic("no_ts", 0).unwrap_err();
    assert!(err.to_string().contains("timestamp"), "{err}");
    assert!(w.add_topic("undefined", 0).is_err());

    w.format("ok", "uint64_t timestamp;float[2] v").unwrap();
    let id = w.add_topic("ok", 0).unwrap();
    assert!(w.add_topic("ok", 0).is_err(), "subscribed twice");
    assert_eq!(w.add_topic("ok", 1).unwrap(), id + 1);
    let err = w.data(id, &[1.0, 2.0]).unwrap_err();
    assert!(
        err.to_string().contains("2 values given; its format has 3"),
        "{err}"
    );
    assert!(w.data(99, &[1.0, 2.0, 3.0]).is_err());
    w.data(id, &[1.0, 2.0, 3.0]).unwrap();
    let log = Log::read(&w.finish()).unwrap();
    assert_eq!(log.topic("ok", 0).unwrap().field("v[1]"), Some(vec![3.0]));
    assert!(log.topic("ok", 1).unwrap().is_empty());
    // The formats that failed were not written.
    assert!(!log.formats.contains_key("a") && !log.formats.contains_key("huge"));
}

#[test]
fn definitions_go_first_whatever_the_call_order() {
    let mut w = Writer::new(0);
    w.format("t", "uint64_t timestamp;int32_t v").unwrap();
    let id = w.add_topic("t", 0).unwrap();
    w.data(id, &[1.0, -5.0]).unwrap();
    // After data: still definitions.
    w.info("late_info", "x");
    w.param_i32("LATE", 3);
    w.format("late", "uint64_t timestamp").unwrap();
    w.data(id, &[2.0, 7.9]).unwrap();
    let log = Log::read(&w.finish()).unwrap();
    assert_eq!(log.info_str("late_info"), Some("x"));
    assert_eq!(log.initial_params["LATE"], ParamValue::Int32(3));
    assert!(log.changed_params.is_empty());
    assert!(log.formats.contains_key("late"));
    // Integers convert toward zero.
    assert_eq!(log.topics[0].field("v"), Some(vec![-5.0, 7.0]));
}

#[test]
fn long_text_is_cut_to_fit_a_message() {
    let mut w = Writer::new(0);
    let long = "é".repeat(40_000);
    w.info("long", &long);
    w.log_message(b'6', 1, &long);
    let log = Log::read(&w.finish()).unwrap();
    let info = log.info_str("long").unwrap();
    assert!(info.len() < 65_535 && info.len() > 65_000, "{}", info.len());
    assert!(info.chars().all(|c| c == 'é'));
    assert!(log.messages[0].text.len() > 65_000);
}
