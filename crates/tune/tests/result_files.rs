//! The committed result files read back through their types and write out
//! as the same bytes: the typed gain, front and plant files are the files.

use std::path::Path;

use quadtune_tune::front::FrontFile;
use quadtune_tune::output::gain_file::GainFile;

fn results() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../results")
}

#[test]
fn every_committed_gain_and_front_file_round_trips_byte_for_byte() {
    let mut seen = 0;
    for entry in std::fs::read_dir(results()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "json") {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        let again = match quadtune_tune::output::schema_of(&text).as_deref() {
            Some("quadtune.gains/1") => {
                let file = GainFile::from_json(&text, &path).unwrap();
                assert!(
                    file.provenance.is_some() && file.score.is_some(),
                    "{}: quadtune's own blocks read as typed",
                    path.display()
                );
                file.to_text()
            }
            Some("quadtune.front/1") => FrontFile::from_json(&text, &path).unwrap().to_text(),
            Some("quadtune.plant/1") => {
                let plant = quadtune_sim::PlantFile::from_file(&path).unwrap();
                serde_json::to_string_pretty(&plant).unwrap() + "\n"
            }
            other => panic!("{}: schema {other:?}", path.display()),
        };
        assert!(again == text, "{} does not round-trip", path.display());
        seen += 1;
    }
    assert!(seen >= 4, "{seen} files");
}
