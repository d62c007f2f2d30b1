//! Plant files (spec 8) and a case's excitation: the committed plant file
//! and the shipped x500 mutated, read and flown or refused by field, never
//! a panic, accepted exactly as an independent oracle of the bounds
//! allows.

use std::path::Path;

use proptest::prelude::*;
use quadtune_sim::{PlantFile, Scenario, x500_scenario};

fn committed_plant() -> serde_json::Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../results/x500-payload-plant.json");
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// `v` written to a file of its own and read back.
fn read(v: &serde_json::Value) -> Result<PlantFile, String> {
    static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("quadtune-plant-{}-{n}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("p.json");
    std::fs::write(&path, serde_json::to_string(v).unwrap()).unwrap();
    let read = PlantFile::from_file(&path).map_err(|e| e.to_string());
    std::fs::remove_dir_all(&dir).unwrap();
    read
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// `results/x500-payload-plant.json` with roll's E, tau_m and T_d,
    /// the hover thrust, the rate and the number of roll windows mutated.
    #[test]
    fn a_mutated_plant_file_is_flown_or_refused_by_its_field(
        e in prop_oneof![1.0..1e3f64, -1e3..1e-4f64, 1e6..1e9f64],
        tau in prop_oneof![1e-3..1.0f64, -1.0..1e-5f64, 2.5..1e3f64],
        delay in prop_oneof![0.0..0.4f64, -1.0..-1e-9f64, 0.6..10.0f64],
        hover in prop_oneof![0.3..0.95f64, -1.0..0.0f64, 1.0..3.0f64],
        rate in prop_oneof![100.0..2000.0f64, -10.0..0.5f64],
        windows in prop_oneof![0usize..3, 1001usize..1100],
    ) {
        let mut v = committed_plant();
        let roll = &mut v["axes"]["roll"];
        roll["effectiveness_rad_s2"] = e.into();
        roll["motor_time_constant_s"] = tau.into();
        roll["delay_s"] = delay.into();
        roll["windows_s"] = serde_json::json!(vec![[1.0, 2.0]; windows]);
        v["hover_thrust"] = hover.into();
        v["rate_hz"] = rate.into();
        let fields_ok = (1e-3..=1e6).contains(&e)
            && (1e-4..=2.0).contains(&tau)
            && (0.0..=0.5).contains(&delay)
            && hover > 0.0
            && hover < 1.0
            && rate >= 1.0
            && windows <= 1000;
        match read(&v) {
            Ok(plant) => {
                prop_assert!(fields_ok, "read {e} {tau} {delay} {hover} {rate} {windows}");
                // Flown on the x500: a scenario, or problems naming fields.
                match x500_scenario().with_plant(&plant) {
                    Ok(s) => prop_assert!(s.problems().0.is_empty()),
                    Err(p) => prop_assert!(!p.0.is_empty()),
                }
            }
            Err(msg) => {
                prop_assert!(!fields_ok, "refused in bounds: {msg}");
                prop_assert!(msg.contains("p.json: "), "{msg}");
                let named = ["effectiveness_rad_s2", "motor_time_constant_s", "delay_s", "hover_thrust", "rate_hz", "windows_s"]
                    .iter()
                    .any(|f| msg.contains(f));
                prop_assert!(named, "{msg}");
            }
        }
    }

    /// The shipped x500 with an excitation on one of its step cases:
    /// accepted exactly when the axis is a rate axis the case does not
    /// step, and the amplitude is in (0, 0.5] rad.
    #[test]
    fn a_mutated_excitation_is_read_or_refused_by_its_field(
        axis in prop_oneof![Just("roll"), Just("pitch"), Just("yaw"), Just("altitude")],
        case in 0usize..4,
        amplitude in prop_oneof![1e-3..0.5f64, -1.0..0.0f64, 0.5001..10.0f64],
        axis_s in prop_oneof![0.1..20.0f64, -5.0..0.0f64],
    ) {
        let mut v: serde_json::Value = serde_json::from_str(quadtune_sim::X500_SCENARIO_JSON).unwrap();
        let stepped = v["cases"][case]["steps"][0]["axis"].as_str().unwrap_or("").to_string();
        v["cases"][case]["excitation"] = serde_json::json!({
            "axes": [axis], "start_s": 1.0, "axis_s": axis_s, "amplitude_rad": amplitude
        });
        let ok = axis != "altitude"
            && axis != stepped
            && amplitude > 0.0
            && amplitude <= 0.5
            && axis_s > 0.0
            && v["cases"][case].get("regulation").is_none();
        let text = serde_json::to_string(&v).unwrap();
        match Scenario::from_json(&text, Path::new("x.json")) {
            Ok(_) => prop_assert!(ok, "accepted {axis} {case} {amplitude} {axis_s}"),
            Err(e) => {
                let msg = e.to_string();
                prop_assert!(!ok, "refused: {msg}");
                prop_assert!(msg.contains(&format!("cases[{case}].excitation")), "{msg}");
            }
        }
    }
}

/// A folder of its own for one test.
fn folder(what: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("quadtune-{what}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The x500 scenario, its `plant` naming `plant`, written to `dir/s.json`.
fn scenario_naming(dir: &Path, plant: &str) -> std::path::PathBuf {
    let mut v: serde_json::Value = serde_json::from_str(quadtune_sim::X500_SCENARIO_JSON).unwrap();
    v["plant"] = plant.into();
    let path = dir.join("s.json");
    std::fs::write(&path, serde_json::to_string(&v).unwrap()).unwrap();
    path
}

/// `Scenario::from_file(scenario)`'s error, with a writer waiting at the
/// FIFO `fifo` the whole time: a reader that opens the FIFO meets it and
/// reads an empty file instead of hanging, and one that refuses it leaves
/// the writer to be let go here (a read-write open of a FIFO never waits).
fn error_with_fifo_writer(scenario: &Path, fifo: &Path) -> String {
    let writer = {
        let fifo = fifo.to_path_buf();
        std::thread::spawn(move || drop(std::fs::OpenOptions::new().write(true).open(fifo)))
    };
    let result = Scenario::from_file(scenario).map(|_| ());
    // Held until the writer is through: it may not have begun to wait yet.
    let let_go = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(fifo)
        .unwrap();
    writer.join().unwrap();
    drop(let_go);
    result.unwrap_err().to_string()
}

/// What a refusal of the plant `plant` of `dir/s.json` starts with.
fn said(dir: &Path, plant: &str) -> String {
    format!(
        "{}: plant: {}: ",
        dir.join("s.json").display(),
        dir.join(plant).display()
    )
}

#[test]
fn a_plant_path_that_is_a_directory_is_refused_naming_the_scenario_and_field() {
    let dir = folder("plant-dir");
    std::fs::create_dir(dir.join("adir")).unwrap();
    let s = scenario_naming(&dir, "adir");
    let e = Scenario::from_file(&s).unwrap_err().to_string();
    assert_eq!(
        e,
        format!("{}not a regular file but a directory", said(&dir, "adir"))
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_plant_file_too_large_is_refused_without_reading_it() {
    let dir = folder("plant-big");
    // Sparse: the reader must refuse it by its size, without reading it.
    std::fs::File::create(dir.join("big.json"))
        .unwrap()
        .set_len(quadtune_sim::MAX_INPUT_BYTES + 1)
        .unwrap();
    let s = scenario_naming(&dir, "big.json");
    let e = Scenario::from_file(&s).unwrap_err().to_string();
    assert_eq!(
        e,
        format!(
            "{}{} bytes, over the {}-byte limit for an input file",
            said(&dir, "big.json"),
            quadtune_sim::MAX_INPUT_BYTES + 1,
            quadtune_sim::MAX_INPUT_BYTES
        )
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_plant_path_that_is_a_fifo_is_refused_not_waited_on() {
    let dir = folder("plant-fifo");
    let fifo = dir.join("fifo");
    let made = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap();
    assert!(made.success());
    let s = scenario_naming(&dir, "fifo");
    let e = error_with_fifo_writer(&s, &fifo);
    assert_eq!(
        e,
        format!("{}not a regular file but a FIFO", said(&dir, "fifo"))
    );
    // The scenario file itself, by the same reader.
    let e = error_with_fifo_writer(&fifo, &fifo);
    assert_eq!(
        e,
        format!("{}: not a regular file but a FIFO", fifo.display())
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_plant_path_may_be_absolute_or_out_of_the_scenarios_folder() {
    let dir = folder("plant-absolute");
    let committed =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../results/x500-payload-plant.json");
    let s = scenario_naming(&dir, committed.canonicalize().unwrap().to_str().unwrap());
    assert!(Scenario::from_file(&s).is_ok());
    std::fs::remove_dir_all(&dir).unwrap();
}
