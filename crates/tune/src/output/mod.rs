//! What quadtune writes for others to read: the gain file
//! ([`gain_file`], schema `quadtune.gains/1`), the pictures ([`plots`]), the
//! tuned-vs-paper report and its checks ([`report`]), `simulate`'s report
//! ([`simulation`]), and the JSON Schemas of the file contracts ([`schemas`]).

pub mod gain_file;
pub mod plots;
pub mod report;
pub mod simulation;

/// The JSON Schemas of the file contracts, generated from the types that
/// read and write them: (file name under `schemas/`, schema text). The
/// committed copies are held to these by a test.
pub fn schemas() -> Vec<(&'static str, String)> {
    let text =
        |s: schemars::Schema| serde_json::to_string_pretty(&s).expect("a schema serialises") + "\n";
    vec![
        (
            "quadtune.gains-1.schema.json",
            text(schemars::schema_for!(gain_file::GainFile)),
        ),
        (
            "quadtune.scenario-1.schema.json",
            text(schemars::schema_for!(quadtune_sim::Scenario)),
        ),
        (
            "quadtune.front-1.schema.json",
            text(schemars::schema_for!(crate::front::FrontFile)),
        ),
        (
            "quadtune.plant-1.schema.json",
            text(schemars::schema_for!(quadtune_sim::PlantFile)),
        ),
    ]
}

/// The `schema` a JSON document declares, if it is an object that names one
/// (None for anything else, JSON or not): how a directory's files are told apart.
pub fn schema_of(text: &str) -> Option<String> {
    let doc: serde_json::Value = serde_json::from_str(text).ok()?;
    doc.get("schema")?.as_str().map(str::to_string)
}
