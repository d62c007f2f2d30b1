//! Mutated logs: random bytes flipped, message sizes overwritten, cuts,
//! splices. Reading never panics, and the heap it takes at its peak,
//! measured by a counting allocator, stays within the documented bound per
//! byte read.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::LazyLock;

use proptest::prelude::*;
use proptest::sample::Index;
use quadtune_ulog::{Log, STORED_BYTES_ALLOWANCE, STORED_BYTES_PER_INPUT_BYTE};

/// The system allocator, counting each thread's heap in use and its peak:
/// per thread, so that the tests this binary runs side by side do not
/// count each other's (the reader allocates on its caller's thread only).
struct Counting;

thread_local! {
    static LIVE: Cell<isize> = const { Cell::new(0) };
    static PEAK: Cell<isize> = const { Cell::new(0) };
}

fn count(bytes: isize) {
    // try_with: a thread's last frees may come after its counters are gone.
    let _ = LIVE.try_with(|live| {
        let now = live.get() + bytes;
        live.set(now);
        let _ = PEAK.try_with(|peak| peak.set(peak.get().max(now)));
    });
}

// SAFETY: every call is passed to `System` unchanged; the counters are
// const-initialised thread-locals of Cell<isize>, which never allocate.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            count(layout.size() as isize);
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            count(layout.size() as isize);
        }
        p
    }

    unsafe fn dealloc(&self, p: *mut u8, layout: Layout) {
        unsafe { System.dealloc(p, layout) };
        count(-(layout.size() as isize));
    }

    unsafe fn realloc(&self, p: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let q = unsafe { System.realloc(p, layout, new_size) };
        if !q.is_null() {
            count(new_size as isize - layout.size() as isize);
        }
        q
    }
}

#[global_allocator]
static COUNTING: Counting = Counting;

/// What `f` returns, and the most heap this thread held while it ran
/// beyond what it held before (what it returns included).
fn peak_heap<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let before = LIVE.with(Cell::get);
    PEAK.with(|peak| peak.set(before));
    let out = f();
    let peak = PEAK.with(Cell::get) - before;
    (out, usize::try_from(peak).unwrap_or(0))
}

/// The heap bound on reading `len` bytes.
fn bound(len: usize) -> usize {
    STORED_BYTES_PER_INPUT_BYTE * len + STORED_BYTES_ALLOWANCE
}

struct Input {
    bytes: Vec<u8>,
    /// Offsets of its message headers.
    headers: Vec<usize>,
    /// Where its data section starts (the first subscription).
    data_start: usize,
}

fn input(bytes: Vec<u8>) -> Input {
    let mut headers = common::boundaries(&bytes);
    headers.pop();
    let data_start = common::message_types(&bytes)
        .into_iter()
        .find(|(_, t)| *t == b'A')
        .map_or(bytes.len(), |(at, _)| at);
    Input {
        bytes,
        headers,
        data_start,
    }
}

static REAL: LazyLock<Input> = LazyLock::new(|| input(common::sample("sample_log_small.ulg")));
static MADE: LazyLock<Input> = LazyLock::new(|| input(common::writer_log()));

/// Reads `bytes`, uses what was read, and checks the memory bound on the
/// heap the read took at its peak, refused or not. `tight` adds the bound
/// a mutated real log should keep to: a few mutated bytes cannot make the
/// reader take much more than the log (pyulog's real logs peak at 1.7 to
/// 2.7 bytes per byte read).
fn check(bytes: &[u8], tight: bool) -> Result<(), TestCaseError> {
    let (read, peak) = peak_heap(|| Log::read(bytes));
    prop_assert!(
        peak <= bound(bytes.len()),
        "{peak} bytes of heap at the peak for {} read",
        bytes.len()
    );
    if tight {
        prop_assert!(
            peak <= 3 * bytes.len() + (4 << 20),
            "{peak} for {}",
            bytes.len()
        );
    }
    let Ok(log) = read else {
        return Ok(());
    };
    for t in &log.topics {
        prop_assert_eq!(t.timestamps().len(), t.len());
        let names: Vec<&str> = t.field_names().collect();
        for name in [names.first(), names.last()].into_iter().flatten() {
            prop_assert_eq!(t.field(name).map(|c| c.len()), Some(t.len()));
        }
    }
    for c in &log.changed_params {
        let _ = log.param_at(&c.name, c.timestamp_us);
    }
    let _ = log.info_str("sys_name");
    prop_assert!(log.corrupt.len() <= log.corrupt_total);
    Ok(())
}

fn position(input: &Input, at: Index, definitions_only: bool) -> usize {
    if definitions_only {
        at.index(input.data_start.max(1))
    } else {
        at.index(input.bytes.len())
    }
}

fn flip(input: &Input, flips: &[(Index, u8)], definitions_only: bool) -> Vec<u8> {
    let mut b = input.bytes.clone();
    for (at, xor) in flips {
        let i = position(input, *at, definitions_only);
        b[i] ^= xor | 1;
    }
    b
}

fn resize(input: &Input, sizes: &[(Index, u16)]) -> Vec<u8> {
    let mut b = input.bytes.clone();
    for (which, size) in sizes {
        let at = input.headers[which.index(input.headers.len())];
        b[at..at + 2].copy_from_slice(&size.to_le_bytes());
    }
    b
}

fn splice(input: &Input, at: Index, remove: usize, insert: &[u8]) -> Vec<u8> {
    let mut b = input.bytes.clone();
    let at = at.index(b.len());
    let end = (at + remove).min(b.len());
    b.splice(at..end, insert.iter().copied());
    b
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn real_log_with_bytes_flipped(flips in prop::collection::vec((any::<Index>(), any::<u8>()), 1..24), defs in any::<bool>()) {
        check(&flip(&REAL, &flips, defs), true)?;
    }

    #[test]
    fn real_log_with_sizes_overwritten(sizes in prop::collection::vec((any::<Index>(), any::<u16>()), 1..8)) {
        check(&resize(&REAL, &sizes), true)?;
    }

    #[test]
    fn real_log_cut_anywhere(at in any::<Index>()) {
        let cut = at.index(REAL.bytes.len() + 1);
        check(&REAL.bytes[..cut], true)?;
    }

    #[test]
    fn real_log_with_bytes_spliced(at in any::<Index>(), remove in 0usize..64, insert in prop::collection::vec(any::<u8>(), 0..256)) {
        check(&splice(&REAL, at, remove, &insert), true)?;
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 384, ..ProptestConfig::default() })]

    #[test]
    fn made_log_with_bytes_flipped(flips in prop::collection::vec((any::<Index>(), any::<u8>()), 1..24), defs in any::<bool>()) {
        check(&flip(&MADE, &flips, defs), false)?;
    }

    #[test]
    fn made_log_with_sizes_overwritten(sizes in prop::collection::vec((any::<Index>(), any::<u16>()), 1..8)) {
        check(&resize(&MADE, &sizes), false)?;
    }

    #[test]
    fn made_log_cut_and_spliced(at in any::<Index>(), remove in 0usize..64, insert in prop::collection::vec(any::<u8>(), 0..256), cut in any::<Index>()) {
        let b = splice(&MADE, at, remove, &insert);
        let cut = cut.index(b.len() + 1);
        check(&b[..cut], false)?;
    }

    #[test]
    fn random_bytes_after_a_header(tail in prop::collection::vec(any::<u8>(), 0..2048)) {
        let mut b = MADE.bytes[..16].to_vec();
        b.extend_from_slice(&tail);
        check(&b, false)?;
    }
}

/// Inputs built to make the reader keep as much as it can per byte: each
/// stays within the bound.
#[test]
fn worst_case_inputs_stay_within_the_memory_bound() {
    fn msg(ty: u8, payload: &[u8]) -> Vec<u8> {
        let mut m = (payload.len() as u16).to_le_bytes().to_vec();
        m.push(ty);
        m.extend_from_slice(payload);
        m
    }
    fn key_value(key: &str, value: &[u8]) -> Vec<u8> {
        let mut p = vec![key.len() as u8];
        p.extend_from_slice(key.as_bytes());
        p.extend_from_slice(value);
        p
    }
    let header = MADE.bytes[..16].to_vec();
    let mut cases: Vec<(&str, Vec<u8>)> = Vec::new();

    // Formats of one-letter fields.
    let mut b = header.clone();
    for i in 0..60 {
        let mut text = format!("f{i}:");
        while text.len() < 65_000 {
            text.push_str("a b;");
        }
        b.extend(msg(b'F', text.as_bytes()));
    }
    b.extend(msg(b'F', b"a:uint8_t x"));
    cases.push(("formats", b));

    // Info arrays of int16_t, one Value per two bytes.
    let mut b = header.clone();
    for i in 0..60 {
        b.extend(msg(
            b'I',
            &key_value(&format!("int16_t[32000] k{i}"), &[1; 64_000]),
        ));
    }
    cases.push(("info arrays", b));

    // Short data-section messages of every kind kept.
    let mut b = header.clone();
    b.extend(msg(b'F', b"t:uint64_t timestamp"));
    for i in 0..=255u8 {
        let mut p = vec![i];
        p.extend_from_slice(&u16::from(i).to_le_bytes());
        p.push(b't');
        b.extend(msg(b'A', &p));
    }
    for i in 0..100_000u32 {
        match i % 5 {
            0 => b.extend(msg(b'L', &[b'6', 0, 0, 0, 0, 0, 0, 0, 0])),
            1 => b.extend(msg(b'O', &[1, 0])),
            2 => b.extend(msg(b'P', &key_value("float x", &[0; 4]))),
            3 => b.extend(msg(b'Q', &{
                let mut p = vec![1];
                p.extend(key_value("int32_t y", &[0; 4]));
                p
            })),
            _ => {
                let mut p = (i as u16 % 256).to_le_bytes().to_vec();
                p.extend_from_slice(&[0; 8]);
                b.extend(msg(b'D', &p));
            }
        }
    }
    cases.push(("data messages", b));

    // Many formats, each subscribed: as many topics and layouts as it gets.
    let mut b = header.clone();
    for i in 0..MAX_FORMATS_USED {
        b.extend(msg(
            b'F',
            format!("t{i}:uint64_t timestamp;uint8_t[64] v").as_bytes(),
        ));
    }
    for i in 0..MAX_FORMATS_USED {
        let mut p = vec![0];
        p.extend_from_slice(&(i as u16).to_le_bytes());
        p.extend_from_slice(format!("t{i}").as_bytes());
        b.extend(msg(b'A', &p));
    }
    cases.push(("topics", b));

    // A format of 65 000 one-byte fields with long names, subscribed under
    // every multi_id: its layout built once, within the memory the file's
    // size allows, or refused (hostile.rs checks which).
    let mut b = header.clone();
    let name = "n".repeat(200);
    b.extend(msg(b'F', format!("leaf:uint8_t {name}").as_bytes()));
    b.extend(msg(b'F', b"wide:uint64_t timestamp;leaf[65000] l"));
    for i in 0..=255u8 {
        let mut p = vec![i];
        p.extend_from_slice(&u16::from(i).to_le_bytes());
        p.extend_from_slice(b"wide");
        b.extend(msg(b'A', &p));
    }
    cases.push(("a layout too large", b));

    for (what, bytes) in cases {
        let (log, peak) = peak_heap(|| Log::read(&bytes));
        log.unwrap_or_else(|e| panic!("{what}: {e}"));
        eprintln!(
            "{what}: {:.2} bytes of heap at the peak per byte read",
            peak as f64 / bytes.len() as f64
        );
        assert!(
            peak <= bound(bytes.len()),
            "{what}: {peak} bytes of heap at the peak for {} read ({:.1} per byte)",
            bytes.len(),
            peak as f64 / bytes.len() as f64
        );
    }
}

/// The allocator counts what the reader takes: pyulog's logs, read whole,
/// peak at a small multiple of their size, and a 1 MB allocation inside
/// the measured call counts as 1 MB.
#[test]
fn the_counting_allocator_measures_the_reader() {
    let (v, peak) = peak_heap(|| vec![1u8; 1 << 20]);
    assert!((1 << 20..(1 << 20) + 1024).contains(&peak), "{peak}");
    drop(v);
    for name in ["sample_log_small.ulg", "sample.ulg"] {
        let bytes = common::sample(name);
        let (log, peak) = peak_heap(|| Log::read(&bytes).unwrap());
        assert!(!log.topics.is_empty());
        assert!(
            peak > bytes.len() && peak < 3 * bytes.len(),
            "{name}: {peak} bytes of heap for {}",
            bytes.len()
        );
    }
}

const MAX_FORMATS_USED: usize = 10_000;
