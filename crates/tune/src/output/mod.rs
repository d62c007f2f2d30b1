//! What quadtune writes for others to read: the gain file
//! ([`gain_file`], schema `quadtune.gains/1`), the pictures ([`plots`]) and
//! the tuned-vs-paper report and its checks ([`report`]).

pub mod gain_file;
pub mod plots;
pub mod report;
pub mod simulation;

/// The `schema` a JSON document declares, if it is an object that names one
/// (None for anything else, JSON or not): how a directory's files are told apart.
pub fn schema_of(text: &str) -> Option<String> {
    let doc: serde_json::Value = serde_json::from_str(text).ok()?;
    doc.get("schema")?.as_str().map(str::to_string)
}
