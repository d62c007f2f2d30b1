//! What quadtune writes for others to read: the gain file
//! ([`gain_file`], schema `quadtune.gains/1`), the pictures ([`plots`]) and
//! the tuned-vs-paper report and its checks ([`report`]).

pub mod gain_file;
pub mod plots;
pub mod report;
