//! The JSON Schemas of the file contracts: the committed copies in
//! `schemas/` are what the types generate (regenerate with
//! `quadtune schema gains > schemas/quadtune.gains-1.schema.json`, and
//! likewise `scenario` and `front`), and every committed gain, front and
//! scenario file validates against them, checked by the `jsonschema` crate,
//! an implementation independent of the one that wrote them.

use std::path::{Path, PathBuf};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn the_committed_schemas_are_what_the_types_generate() {
    for (name, generated) in quadtune_tune::output::schemas() {
        let path = repo().join("schemas").join(name);
        let committed = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            committed == generated,
            "{} is stale: regenerate it with quadtune schema",
            path.display()
        );
    }
}

fn validator(name: &str) -> jsonschema::Validator {
    jsonschema::validator_for(&json(&repo().join("schemas").join(name))).unwrap()
}

fn assert_valid(v: &jsonschema::Validator, path: &Path) {
    let doc = json(path);
    let errors: Vec<String> = v
        .iter_errors(&doc)
        .map(|e| format!("{}: {e}", e.instance_path))
        .collect();
    assert!(errors.is_empty(), "{}: {errors:#?}", path.display());
}

#[test]
fn every_committed_file_validates_against_its_schema() {
    let gains = validator("quadtune.gains-1.schema.json");
    let front = validator("quadtune.front-1.schema.json");
    let scenario = validator("quadtune.scenario-1.schema.json");
    let mut checked = 0;
    for dir in ["results", "scenarios"] {
        for entry in std::fs::read_dir(repo().join(dir)).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_none_or(|e| e != "json") {
                continue;
            }
            let v = match json(&path)["schema"].as_str() {
                Some("quadtune.gains/1") => &gains,
                Some("quadtune.front/1") => &front,
                Some("quadtune.scenario/1") => &scenario,
                other => panic!("{}: schema {other:?}", path.display()),
            };
            assert_valid(v, &path);
            checked += 1;
        }
    }
    assert!(checked >= 7, "{checked} files");
}

#[test]
fn the_schemas_refuse_what_the_readers_refuse() {
    let gains = validator("quadtune.gains-1.schema.json");
    let mut doc = json(&repo().join("results/flight-gains.json"));
    assert!(gains.is_valid(&doc));
    doc["axes"]["roll"]["kf"] = serde_json::json!(1.0);
    assert!(!gains.is_valid(&doc), "an unknown gain");
    let mut doc = json(&repo().join("results/flight-gains.json"));
    doc["schema"] = serde_json::json!("quadtune.gains/2");
    assert!(!gains.is_valid(&doc), "another version");
    let scenario = validator("quadtune.scenario-1.schema.json");
    let mut doc = json(&repo().join("scenarios/paper.json"));
    doc["vehicle"]["mass"] = serde_json::json!(1.34);
    assert!(!scenario.is_valid(&doc), "an unknown vehicle field");
}
