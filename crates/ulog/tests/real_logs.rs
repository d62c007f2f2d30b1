//! pyulog's sample logs read as pyulog reads them: tests/data/ulog/
//! expected.json was written by pyulog (see SOURCE.md there).

use std::collections::BTreeSet;
use std::path::PathBuf;

use quadtune_ulog::{Log, ParamValue, Value};
use serde_json::Value as Json;

fn data_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/ulog")
}

fn expected() -> Json {
    let text = std::fs::read_to_string(data_dir().join("expected.json")).expect("expected.json");
    serde_json::from_str(&text).expect("expected.json is JSON")
}

fn read(name: &str) -> Log {
    Log::read_file(&data_dir().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// A JSON number as f64. pyulog's float32 values were written as the f64
/// of the same value (numpy's float32 -> float is exact), and JSON keeps
/// an f64 exactly (shortest round-trip digits both ways), so the reader's
/// f32 -> f64 must equal it exactly: no tolerance.
fn num(v: &Json) -> f64 {
    v.as_f64().expect("a number")
}

fn param_matches(actual: &ParamValue, expected: &Json) -> bool {
    match actual {
        // pyulog gives int32_t parameters as int, float ones as float.
        ParamValue::Int32(v) => expected.as_i64() == Some(i64::from(*v)),
        ParamValue::Float(v) => expected.is_f64() && expected.as_f64() == Some(f64::from(*v)),
    }
}

fn check(name: &str, exp: &Json) {
    let log = read(name);
    assert!(log.truncated.is_none(), "{name}: {:?}", log.truncated);
    assert_eq!(exp["file_corruption"], Json::Bool(false));
    assert!(log.corrupt.is_empty(), "{name}: {:?}", log.corrupt);
    assert_eq!(log.corrupt_total, 0);
    assert_eq!(
        Json::Bool(log.appended_data),
        exp["has_data_appended"],
        "{name}"
    );
    assert_eq!(
        Some(log.start_timestamp_us),
        exp["start_timestamp"].as_u64()
    );

    // pyulog lists the subscriptions with data; this reader lists every
    // subscription, so those with samples must be pyulog's list.
    let with_data: Vec<(String, u64, u64)> = log
        .topics
        .iter()
        .filter(|t| !t.is_empty())
        .map(|t| (t.name.clone(), u64::from(t.multi_id), t.len() as u64))
        .collect();
    let want: Vec<(String, u64, u64)> = exp["topics"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t[0].as_str().unwrap().to_string(),
                t[1].as_u64().unwrap(),
                t[2].as_u64().unwrap(),
            )
        })
        .collect();
    assert_eq!(with_data, want, "{name}: topics");
    // The list is sorted by name then multi_id, as promised.
    let keys: Vec<_> = log.topics.iter().map(|t| (&t.name, t.multi_id)).collect();
    let mut sorted = keys.clone();
    sorted.sort();
    assert_eq!(keys, sorted);

    assert_eq!(
        Some(log.initial_params.len() as u64),
        exp["initial_param_count"].as_u64(),
        "{name}"
    );
    for (p, v) in exp["params"].as_object().unwrap() {
        let actual = log
            .initial_params
            .get(p)
            .unwrap_or_else(|| panic!("{name}: {p}"));
        assert!(param_matches(actual, v), "{name}: {p}: {actual:?} vs {v}");
        assert_eq!(log.param(p), Some(num(v)));
    }
    for (k, v) in exp["info"].as_object().unwrap() {
        assert_eq!(log.info_str(k), v.as_str(), "{name}: info {k}");
    }
    let multi: Vec<(String, u64)> = log
        .multi_info
        .iter()
        .map(|(k, v)| (k.clone(), v.len() as u64))
        .collect();
    let want_multi: Vec<(String, u64)> = exp["multi_info_sets"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), v.as_u64().unwrap()))
        .collect();
    assert_eq!(multi, want_multi, "{name}: multi info");

    let dropouts: Vec<(u64, u64)> = log
        .dropouts
        .iter()
        .map(|d| (d.timestamp_us, u64::from(d.duration_ms)))
        .collect();
    let want_dropouts: Vec<(u64, u64)> = exp["dropouts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| (d[0].as_u64().unwrap(), d[1].as_u64().unwrap()))
        .collect();
    assert_eq!(dropouts, want_dropouts, "{name}: dropouts");

    let plain: Vec<_> = log.messages.iter().filter(|m| m.tag.is_none()).collect();
    let tagged = log.messages.iter().filter(|m| m.tag.is_some()).count();
    assert_eq!(
        Some(plain.len() as u64),
        exp["logged_message_count"].as_u64()
    );
    assert_eq!(Some(tagged as u64), exp["tagged_message_count"].as_u64());
    if let Some(first) = exp["first_logged_message"].as_array() {
        let m = plain[0];
        assert_eq!(Some(m.timestamp_us), first[0].as_u64());
        assert_eq!(Some(u64::from(m.level)), first[1].as_u64());
        assert_eq!(Some(m.text.as_str()), first[2].as_str());
    }

    let changed = exp["changed_params"].as_array().unwrap();
    assert_eq!(log.changed_params.len(), changed.len(), "{name}: changes");
    for (c, e) in log.changed_params.iter().zip(changed) {
        assert_eq!(Some(c.timestamp_us), e[0].as_u64(), "{name}: {c:?}");
        assert_eq!(Some(c.name.as_str()), e[1].as_str());
        assert!(param_matches(&c.value, &e[2]), "{c:?} vs {e}");
        assert_eq!(
            log.param_at(&c.name, c.timestamp_us),
            Some(c.value.as_f64())
        );
    }
    for bit in 0..2u8 {
        let names: BTreeSet<&str> = log
            .default_params
            .iter()
            .filter(|d| d.default_types & (1 << bit) != 0)
            .map(|d| d.name.as_str())
            .collect();
        assert_eq!(
            Some(names.len() as u64),
            exp["default_param_counts"][bit.to_string()].as_u64(),
            "{name}: defaults of type {bit}"
        );
    }

    let samples = exp["samples"].as_array().unwrap();
    assert!(samples.len() >= 3, "{name}: expected.json checks 3 topics");
    for s in samples {
        let topic_name = s["topic"].as_str().unwrap();
        let multi_id = s["multi_id"].as_u64().unwrap() as u8;
        let topic = log
            .topic(topic_name, multi_id)
            .unwrap_or_else(|| panic!("{name}: {topic_name}/{multi_id}"));
        for (field, want) in s["fields"].as_object().unwrap() {
            assert!(topic.has_field(field), "{name}: {topic_name}.{field}");
            let column = topic.field(field).unwrap();
            assert_eq!(column.len(), topic.len());
            for (i, v) in want["indices"]
                .as_array()
                .unwrap()
                .iter()
                .zip(want["values"].as_array().unwrap())
            {
                let i = i.as_u64().unwrap() as usize;
                assert_eq!(column[i], num(v), "{name}: {topic_name}.{field}[{i}]");
            }
        }
        let ts: Vec<f64> = topic.timestamps().iter().map(|&t| t as f64).collect();
        assert_eq!(Some(ts), topic.field("timestamp"));
    }
}

#[test]
fn every_sample_log_reads_as_pyulog_reads_it() {
    let exp = expected();
    let logs = exp["logs"].as_object().unwrap();
    assert_eq!(logs.len(), 5);
    for (name, e) in logs {
        check(name, e);
    }
}

#[test]
fn appended_hardfault_data_is_read() {
    // The three appended parts each hold one hardfault_plain 'M' message.
    let log = read("sample_appended_multiple.ulg");
    assert!(log.appended_data);
    let sets = &log.multi_info["hardfault_plain"];
    assert_eq!(sets.len(), 3);
    for v in sets {
        match v {
            Value::Str(s) => assert!(s.len() > 1000, "{}", s.len()),
            other => panic!("{other:?}"),
        }
    }
}

#[test]
fn field_names_flatten_like_pyulog() {
    let log = read("sample_log_small.ulg");
    let t = log.topic("sensor_combined", 0).unwrap();
    let names: Vec<&str> = t.field_names().collect();
    assert_eq!(names[0], "timestamp");
    assert!(names.contains(&"gyro_rad[0]") && names.contains(&"gyro_rad[2]"));
    assert!(!names.iter().any(|n| n.contains("_padding")), "{names:?}");
    assert!(t.field("no_such_field").is_none());
    // Every format's size covers its fields.
    for f in log.formats.values() {
        assert!(f.size > 0 && f.size <= quadtune_ulog::MAX_FORMAT_SIZE);
    }
    // The uint8_t[] multi info is kept as bytes.
    let events = read("sample_px4_events.ulg");
    assert!(matches!(
        events.multi_info["metadata_events"][0],
        Value::Bytes(ref b) if !b.is_empty()
    ));
}

#[test]
fn io_errors_are_not_format_errors() {
    let missing = data_dir().join("no_such_file.ulg");
    match Log::read_file(&missing) {
        Err(quadtune_ulog::Error::Io { path, .. }) => assert_eq!(path, missing),
        other => panic!("{other:?}"),
    }
}
