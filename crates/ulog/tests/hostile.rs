//! Cut, corrupt and malicious logs: read as far as they are whole, or
//! refused with an error that says where and what; never a panic.

mod common;

use quadtune_ulog::{Error, Log, MAX_CORRUPTIONS_KEPT, MAX_FILE_BYTES, MAX_FORMATS};

fn msg(ty: u8, payload: &[u8]) -> Vec<u8> {
    let mut m = (payload.len() as u16).to_le_bytes().to_vec();
    m.push(ty);
    m.extend_from_slice(payload);
    m
}

fn header() -> Vec<u8> {
    let mut h = vec![0x55, 0x4c, 0x6f, 0x67, 0x01, 0x12, 0x35, 1];
    h.extend_from_slice(&1_000u64.to_le_bytes());
    h
}

fn flag_bits(incompat: [u8; 8], offsets: [u64; 3]) -> Vec<u8> {
    let mut p = vec![0u8; 8];
    p.extend_from_slice(&incompat);
    for o in offsets {
        p.extend_from_slice(&o.to_le_bytes());
    }
    msg(b'B', &p)
}

fn format(text: &str) -> Vec<u8> {
    msg(b'F', text.as_bytes())
}

fn add(multi_id: u8, msg_id: u16, name: &str) -> Vec<u8> {
    let mut p = vec![multi_id];
    p.extend_from_slice(&msg_id.to_le_bytes());
    p.extend_from_slice(name.as_bytes());
    msg(b'A', &p)
}

fn data(msg_id: u16, timestamp: u64, rest: &[u8]) -> Vec<u8> {
    let mut p = msg_id.to_le_bytes().to_vec();
    p.extend_from_slice(&timestamp.to_le_bytes());
    p.extend_from_slice(rest);
    msg(b'D', &p)
}

fn sync() -> Vec<u8> {
    msg(b'S', &[0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12])
}

fn log_of(parts: &[Vec<u8>]) -> Vec<u8> {
    let mut out = header();
    for p in parts {
        out.extend_from_slice(p);
    }
    out
}

/// A minimal log with topic "t" (a timestamp and an f32), `n` samples.
fn small_log(n: u64) -> Vec<Vec<u8>> {
    let mut parts = vec![
        flag_bits([0; 8], [0; 3]),
        format("t:uint64_t timestamp;float v;"),
        add(0, 0, "t"),
    ];
    for i in 0..n {
        parts.push(data(0, 100 + i, &(i as f32).to_le_bytes()));
    }
    parts
}

fn format_error(parts: &[Vec<u8>]) -> (Option<usize>, String, String) {
    match Log::read(&log_of(parts)) {
        Err(e @ Error::Format { .. }) => {
            let text = e.to_string();
            let Error::Format { offset, format, .. } = e else {
                unreachable!()
            };
            (offset, format, text)
        }
        other => panic!("expected a format error, got {other:?}"),
    }
}

#[test]
fn a_log_cut_near_its_end_reads_as_far_as_it_goes() {
    for bytes in [common::sample("sample_log_small.ulg"), common::writer_log()] {
        let full = Log::read(&bytes).unwrap();
        let ends = common::boundaries(&bytes);
        assert_eq!(*ends.last().unwrap(), bytes.len());
        for cut in bytes.len() - 200..bytes.len() {
            let log = Log::read(&bytes[..cut]).unwrap_or_else(|e| panic!("cut at {cut}: {e}"));
            let at_boundary = ends.binary_search(&cut).is_ok();
            assert_eq!(log.truncated.is_none(), at_boundary, "cut at {cut}");
            if let Some(t) = &log.truncated {
                assert!(t.offset < cut && cut - t.offset < 200, "{t:?}");
                assert!(ends.binary_search(&t.offset).is_ok(), "{t:?}");
            }
            assert!(log.corrupt.is_empty());
            assert_eq!(log.topics.len(), full.topics.len());
            for (a, b) in log.topics.iter().zip(&full.topics) {
                assert!(a.len() <= b.len());
                assert_eq!(a.timestamps(), &b.timestamps()[..a.len()]);
            }
        }
    }
}

#[test]
fn a_log_cut_in_its_header_or_definitions_is_an_error_or_truncated() {
    let check = |bytes: &[u8], cut: usize| match Log::read(&bytes[..cut]) {
        Ok(log) => {
            let ends = common::boundaries(bytes);
            let at_boundary = ends.binary_search(&cut).is_ok();
            assert_eq!(log.truncated.is_none(), at_boundary, "cut at {cut}");
        }
        Err(e) => {
            let text = e.to_string();
            assert!(text.starts_with("at byte "), "cut at {cut}: {text}");
        }
    };
    // Every offset of the Writer's log up to its first data message.
    let bytes = common::writer_log();
    let first_data = common::message_types(&bytes)
        .into_iter()
        .find(|(_, t)| *t == b'A')
        .unwrap()
        .0;
    for cut in 0..=first_data + 3 {
        check(&bytes, cut);
    }
    for cut in 0..16 {
        assert!(matches!(
            Log::read(&bytes[..cut]),
            Err(Error::NotULog { .. })
        ));
    }
    // A real log: each definitions message cut just into its header, its
    // payload, and at its end.
    let bytes = common::sample("sample_log_small.ulg");
    let types = common::message_types(&bytes);
    let first_data = types.iter().find(|(_, t)| *t == b'A').unwrap().0;
    for (at, _) in types
        .iter()
        .take_while(|(at, _)| *at <= first_data)
        .step_by(7)
    {
        for cut in [at + 1, at + 3, at + 5] {
            check(&bytes, cut);
        }
    }
}

#[test]
fn not_a_ulog() {
    assert!(matches!(
        Log::read(b""),
        Err(Error::NotULog { offset: 0, .. })
    ));
    let mut bad = header();
    bad[3] = b'X';
    let e = Log::read(&bad).unwrap_err();
    assert!(e.to_string().contains("magic"), "{e}");
    // A header alone is an empty log.
    let log = Log::read(&header()).unwrap();
    assert!(log.topics.is_empty() && log.truncated.is_none());
}

#[test]
fn unknown_message_types_are_skipped() {
    let mut parts = small_log(3);
    // One in the definitions, one in the data section.
    parts.insert(2, msg(b'x', b"some future definition"));
    parts.insert(5, msg(b'Z', &[7; 300]));
    let log = Log::read(&log_of(&parts)).unwrap();
    assert!(log.corrupt.is_empty(), "{:?}", log.corrupt);
    assert_eq!(log.topics[0].len(), 3);
    assert_eq!(log.topics[0].field("v"), Some(vec![0.0, 1.0, 2.0]));
}

#[test]
fn format_errors_name_the_format_and_where_it_is() {
    // Defined later than it is used is fine.
    let mut parts = vec![
        format("outer:uint64_t timestamp;inner i"),
        format("inner:float x"),
    ];
    assert!(Log::read(&log_of(&parts)).is_ok());

    parts = vec![format("foo:uint64_t timestamp;bar b")];
    let (offset, name, text) = format_error(&parts);
    assert_eq!((offset, name.as_str()), (Some(16), "foo"));
    assert_eq!(
        text,
        "at byte 16: format 'foo': field type 'bar' is not defined"
    );

    let (_, name, text) = format_error(&[format("me:uint64_t timestamp;me again")]);
    assert_eq!(name, "me");
    assert!(text.contains("contain itself"), "{text}");

    let (_, name, text) = format_error(&[format("a:b x"), format("b:c y"), format("c:a z")]);
    assert!(["a", "b", "c"].contains(&name.as_str()));
    assert!(text.contains("contain itself"), "{text}");

    let (_, name, text) = format_error(&[format("big:uint64_t timestamp;float[1000000000] x")]);
    assert_eq!(name, "big");
    assert!(text.contains("65535"), "{text}");
    let (_, name, _) = format_error(&[format("big:float[99999999999999999999999999] x")]);
    assert_eq!(name, "big");

    let (_, name, text) = format_error(&[format("zero:uint64_t timestamp;float[0] x")]);
    assert_eq!(name, "zero");
    assert!(text.contains("size 0"), "{text}");

    // 17 000 floats fit a field's limit but not the format's.
    let (_, name, text) = format_error(&[format(
        "over:uint64_t timestamp;float[16000] x;float[500] y",
    )]);
    assert_eq!(name, "over");
    assert!(text.contains("over 65535"), "{text}");

    // Nested arrays multiply past the limit.
    let (_, name, _) = format_error(&[
        format("leaf:double[1000] d"),
        format("root:uint64_t timestamp;leaf[1000] l"),
    ]);
    assert_eq!(name, "root");

    // 17 levels of nesting.
    let mut deep = vec![format("n0:float x")];
    for i in 1..17 {
        deep.push(format(&format!("n{i}:n{} x", i - 1)));
    }
    let (_, _, text) = format_error(&deep);
    assert!(text.contains("more than 16 deep"), "{text}");
    deep.pop();
    assert!(Log::read(&log_of(&deep)).is_ok(), "16 levels are allowed");

    for bad in [
        "nocolon",
        "x:float",
        "x:float[3 y",
        "x:float[] y",
        "x:",
        "float:float x",
    ] {
        let (offset, _, _) = format_error(&[format(bad)]);
        assert_eq!(offset, Some(16), "{bad}");
    }
}

#[test]
fn too_many_formats_is_an_error() {
    let mut parts = Vec::new();
    for i in 0..=MAX_FORMATS {
        parts.push(format(&format!("f{i}:float x")));
    }
    let (_, name, text) = format_error(&parts);
    assert_eq!(name, format!("f{MAX_FORMATS}"));
    assert!(text.contains("at most"), "{text}");
}

#[test]
fn unknown_incompatible_flags_are_refused() {
    for (byte, bit) in [(0, 0x02u8), (0, 0x80), (3, 0x01), (7, 0x40)] {
        let mut incompat = [0u8; 8];
        incompat[byte] = bit;
        let mut parts = small_log(1);
        parts[0] = flag_bits(incompat, [0; 3]);
        match Log::read(&log_of(&parts)) {
            Err(Error::IncompatibleFlags {
                offset: 16,
                incompat_flags,
            }) => {
                assert_eq!(incompat_flags, incompat)
            }
            other => panic!("{other:?}"),
        }
    }
    // DATA_APPENDED alone is known.
    let mut parts = small_log(1);
    parts[0] = flag_bits([1, 0, 0, 0, 0, 0, 0, 0], [0; 3]);
    let log = Log::read(&log_of(&parts)).unwrap();
    assert!(log.appended_data);
    // A flag-bits message too short is an error; a longer one is fine.
    let mut parts = small_log(1);
    parts[0] = msg(b'B', &[0; 39]);
    assert!(matches!(
        Log::read(&log_of(&parts)),
        Err(Error::Definitions { offset: 16, .. })
    ));
    parts[0] = msg(b'B', &[0; 48]);
    assert!(Log::read(&log_of(&parts)).is_ok());
}

#[test]
fn appended_data_is_read_after_a_cut_message() {
    // The log proper ends mid-message (a crash); appended data follows at
    // the offset the flag bits give, as PX4's hardfault_log appends it.
    let mut parts = small_log(2);
    let mut bytes = log_of(&parts);
    let cut = data(0, 500, &9f32.to_le_bytes());
    bytes.extend_from_slice(&cut[..7]);
    let offset = bytes.len() as u64;
    bytes.extend_from_slice(&msg(b'M', b"\x00\x17char[5] hardfault_plainboom!"));
    bytes.extend_from_slice(&data(0, 600, &7f32.to_le_bytes()));
    parts[0] = flag_bits([1, 0, 0, 0, 0, 0, 0, 0], [offset, 0, 0]);
    bytes[16..16 + parts[0].len()].copy_from_slice(&parts[0]);
    let log = Log::read(&bytes).unwrap();
    assert!(
        log.truncated.is_none(),
        "the cut message is the crash, not a truncation"
    );
    assert!(log.corrupt.is_empty(), "{:?}", log.corrupt);
    assert_eq!(log.multi_info["hardfault_plain"].len(), 1);
    // The spec: appended data is part of the data section, so the
    // subscription carries over (pyulog starts its subscriptions afresh).
    assert_eq!(log.topics[0].timestamps(), &[100, 101, 600]);

    // An offset outside the file is noted and ignored.
    bytes[16 + 3 + 16..16 + 3 + 24].copy_from_slice(&(10u64 << 40).to_le_bytes());
    // (The cut message then runs into the appended data, as in a reader
    // that knows nothing of appending: whatever it makes of that, no panic.)
    let log = Log::read(&bytes).unwrap();
    assert!(
        log.corrupt[0].reason.contains("appended-data offset"),
        "{:?}",
        log.corrupt
    );
}

#[test]
fn corruption_is_skipped_to_the_next_sync() {
    let mut parts = small_log(3);
    parts.push(msg(0, &[]));
    parts.push(vec![0xAB; 50]);
    parts.push(sync());
    parts.push(data(0, 200, &5f32.to_le_bytes()));
    let bytes = log_of(&parts);
    let log = Log::read(&bytes).unwrap();
    assert_eq!(log.topics[0].timestamps(), &[100, 101, 102, 200]);
    assert_eq!(log.corrupt.len(), 1, "{:?}", log.corrupt);
    let c = &log.corrupt[0];
    assert_eq!(c.skipped_bytes, 3 + 50 + 11);
    assert!(c.reason.contains("sync magic"), "{c:?}");

    // Without a sync after it, the rest is not read.
    let mut parts = small_log(3);
    parts.push(msg(0, &[]));
    parts.push(data(0, 200, &5f32.to_le_bytes()));
    let log = Log::read(&log_of(&parts)).unwrap();
    assert_eq!(log.topics[0].len(), 3);
    assert!(log.corrupt[0].reason.contains("no sync magic follows"));
}

#[test]
fn malformed_data_messages_are_skipped_and_counted() {
    let mut parts = small_log(1);
    parts.push(data(0, 7, &[1, 2])); // too short for the format
    parts.push(data(0, 8, &[0; 8])); // longer than the format
    parts.push(data(5, 9, &[0; 4])); // no subscription
    parts.push(msg(b'O', &[1])); // dropout of 1 byte
    parts.push(msg(b'L', &[b'6', 0])); // logged string without a timestamp
    parts.push(msg(b'A', &[0, 1])); // subscription too short
    parts.push(add(0, 2, "undefined_format"));
    parts.push(msg(b'P', &[200, b'a'])); // key past the end
    parts.push(data(0, 300, &1f32.to_le_bytes()));
    let log = Log::read(&log_of(&parts)).unwrap();
    assert_eq!(log.topics[0].timestamps(), &[100, 300]);
    assert_eq!(log.corrupt_total, 8, "{:#?}", log.corrupt);
    assert!(
        log.corrupt[0].reason.contains("'t' sample of 10 bytes"),
        "{:?}",
        log.corrupt[0]
    );
    assert!(
        log.corrupt[2]
            .reason
            .contains("msg_id 5 has no subscription")
    );
    assert!(log.corrupt[6].reason.contains("undefined_format"));
}

#[test]
fn corruptions_kept_are_bounded_and_all_counted() {
    let mut parts = small_log(1);
    for _ in 0..1000 {
        parts.push(data(9, 1, &[]));
    }
    let log = Log::read(&log_of(&parts)).unwrap();
    assert_eq!(log.corrupt.len(), MAX_CORRUPTIONS_KEPT);
    assert_eq!(log.corrupt_total, 1000);
}

#[test]
fn a_subscription_without_timestamp_is_refused_and_its_data_skipped() {
    let parts = vec![format("nots:float x"), add(0, 0, "nots"), data(0, 1, &[])];
    let log = Log::read(&log_of(&parts)).unwrap();
    assert!(log.topics.is_empty());
    assert!(
        log.corrupt[0].reason.contains("timestamp"),
        "{:?}",
        log.corrupt
    );
}

#[test]
fn unsubscribed_ids_no_longer_take_data() {
    let mut parts = small_log(1);
    parts.push(msg(b'R', &0u16.to_le_bytes()));
    parts.push(data(0, 5, &[0; 4]));
    let log = Log::read(&log_of(&parts)).unwrap();
    assert_eq!(log.topics[0].len(), 1);
    assert_eq!(log.corrupt_total, 1);
}

#[test]
fn layouts_cannot_outgrow_the_file() {
    // A format of 65 535 one-byte fields with long names, subscribed many
    // times under many multi_ids: its layout is built once, within the
    // memory the file's size allows, or refused.
    let name = "n".repeat(200);
    let mut parts = vec![
        format(&format!("leaf:uint8_t {name}")),
        format("wide:uint64_t timestamp;leaf[65000] l"),
    ];
    for i in 0..=255u8 {
        parts.push(add(i, u16::from(i), "wide"));
    }
    // (fuzz.rs measures the heap this file takes.)
    let log = Log::read(&log_of(&parts)).unwrap();
    assert!(log.topics.is_empty());
    assert!(
        log.corrupt[0].reason.contains("memory"),
        "{:?}",
        log.corrupt[0]
    );

    // A smaller one fits, and its topics share it.
    let parts = vec![
        format("wide:uint64_t timestamp;uint8_t[1000] l"),
        add(0, 0, "wide"),
        add(1, 1, "wide"),
    ];
    let log = Log::read(&log_of(&parts)).unwrap();
    assert_eq!(log.topics.len(), 2);
    assert_eq!(log.topics[1].field_names().count(), 1001);
}

#[test]
fn read_file_refuses_a_file_over_the_limit_without_reading_it() {
    let path = std::env::temp_dir().join(format!("quadtune-ulog-huge-{}.ulg", std::process::id()));
    let file = std::fs::File::create(&path).unwrap();
    // Sparse: no disk is used, and the reader must not read it.
    file.set_len(MAX_FILE_BYTES + 1).unwrap();
    let result = Log::read_file(&path);
    std::fs::remove_file(&path).unwrap();
    match result {
        Err(Error::FileTooLarge { size, limit, .. }) => {
            assert_eq!((size, limit), (MAX_FILE_BYTES + 1, MAX_FILE_BYTES))
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn read_file_refuses_a_fifo_or_a_directory_without_waiting() {
    let dir = std::env::temp_dir().join(format!("quadtune-ulog-kinds-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("adir.ulg")).unwrap();
    match Log::read_file(&dir.join("adir.ulg")) {
        Err(e @ Error::NotAFile { .. }) => {
            assert!(
                e.to_string()
                    .ends_with("adir.ulg: not a regular file but a directory"),
                "{e}"
            )
        }
        other => panic!("{other:?}"),
    }
    let fifo = dir.join("fifo.ulg");
    let made = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap();
    assert!(made.success());
    // A writer waits at the FIFO throughout: a reader that opened it would
    // read it empty, never hang; one that refuses it leaves the writer to
    // be let go by a read-write open, which never waits.
    let writer = {
        let fifo = fifo.clone();
        std::thread::spawn(move || drop(std::fs::OpenOptions::new().write(true).open(fifo)))
    };
    let result = quadtune_ulog::read_file_bytes(&fifo);
    // Held until the writer is through: it may not have begun to wait yet.
    let let_go = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(&fifo)
        .unwrap();
    writer.join().unwrap();
    drop(let_go);
    std::fs::remove_dir_all(&dir).unwrap();
    match result {
        Err(e @ Error::NotAFile { .. }) => {
            assert!(
                e.to_string()
                    .ends_with("fifo.ulg: not a regular file but a FIFO"),
                "{e}"
            )
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn malformed_definitions_are_errors_with_offsets() {
    let p = msg(b'P', b"\x0dint32_t PARAMxx"); // 2 value bytes
    let parts = vec![flag_bits([0; 8], [0; 3]), p];
    let e = Log::read(&log_of(&parts)).unwrap_err();
    assert!(
        e.to_string()
            .starts_with("at byte 59: 'P' message: parameter 'PARAM'"),
        "{e}"
    );
    let parts = vec![msg(b'I', b"\x05nokey")];
    let e = Log::read(&log_of(&parts)).unwrap_err();
    assert!(e.to_string().contains("not 'type name'"), "{e}");
    let parts = vec![msg(0, &[])];
    assert!(matches!(
        Log::read(&log_of(&parts)),
        Err(Error::Definitions { offset: 16, .. })
    ));
}

#[test]
fn padding_fields_are_charged_to_the_layout_budget() {
    // The file: a format of 4 360 one-byte padding fields, nested
    // 15 times in each of 9 999 subscribed formats. Padding keeps nothing,
    // but each field is still visited once per layout, so uncharged it cost
    // 65 416 visits a layout (seconds for a 0.5 MB file).
    let padding_fields = 4_360;
    let mut pad = String::from("pad:");
    for _ in 0..padding_fields {
        pad.push_str("char _padding;");
    }
    let topics = 9_999u16;
    let mut parts = vec![format(&pad)];
    for i in 0..topics {
        parts.push(format(&format!("t{i}:uint64_t timestamp;pad[15] p")));
    }
    for i in 0..topics {
        parts.push(add(0, i, &format!("t{i}")));
    }
    let bytes = log_of(&parts);
    let log = Log::read(&bytes).unwrap();
    // Layouts may take 1 MiB and 2 bytes per input byte; however a field is
    // charged, it costs at least one byte of that, so no more fields can be
    // visited than the budget has bytes.
    let visits_per_layout = 1 + 15 * (1 + padding_fields);
    let visits = log.topics.len() * visits_per_layout;
    let budget = (1 << 20) + 2 * bytes.len();
    assert!(
        visits <= budget,
        "{} layouts visited {visits} fields, more than the {budget}-byte budget",
        log.topics.len()
    );
    assert_eq!(log.topics.len() + log.corrupt_total, usize::from(topics));
    assert!(
        log.corrupt[0].reason.contains("memory"),
        "{:?}",
        log.corrupt[0]
    );
}
