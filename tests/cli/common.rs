//! Fixtures and helpers shared by several command modules.

use crate::util::repo;

pub(crate) const PAPER_GAINS: &str = r#"{
  "schema": "quadtune.gains/1",
  "axes": {
    "roll":     {"kp": 1.0, "ki": 0.01, "kd": 1.2, "n": 100.0, "b": 1.0, "c": 1.0},
    "pitch":    {"kp": 1.0, "ki": 0.01, "kd": 1.0, "n": 100.0, "b": 1.0, "c": 1.0},
    "yaw":      {"kp": 0.8, "ki": 0.01, "kd": 1.1, "n": 100.0, "b": 1.0, "c": 1.0},
    "altitude": {"kp": 3.0, "ki": 0.85, "kd": 3.0, "n": 100.0, "b": 1.0, "c": 1.0}
  },
  "tuned": [],
  "provenance": {"tool": "hand", "method": "Table 2"}
}"#;

pub(crate) fn quadtune_sim_paper() -> String {
    std::fs::read_to_string(repo().join("scenarios/paper.json")).unwrap()
}

/// Ms = max |1 / (1 + L(jw))| of spec 4b's loop L = C P, with
/// P = 1/(J s^2 (tau s + 1)) and C = kp + ki/s + kd N s/(s + N), written out
/// here in plain complex arithmetic: a log grid of 20,000 points a decade
/// over 1e-3 .. 1e4 rad/s, then golden-section search around its largest point.
pub(crate) fn spec_ms(j: f64, tau: f64, kp: f64, ki: f64, kd: f64, n: f64) -> f64 {
    let mul = |a: (f64, f64), b: (f64, f64)| (a.0 * b.0 - a.1 * b.1, a.0 * b.1 + a.1 * b.0);
    let inv = |a: (f64, f64)| {
        let d = a.0 * a.0 + a.1 * a.1;
        (a.0 / d, -a.1 / d)
    };
    let sensitivity = |w: f64| {
        // C(jw): N jw / (N + jw) = (N w^2 + j N^2 w) / (N^2 + w^2).
        let d = n * n + w * w;
        let c = (kp + kd * n * w * w / d, -ki / w + kd * n * n * w / d);
        // P(jw) = 1 / (-J w^2 (1 + j tau w)).
        let p = inv((-j * w * w, -j * w * w * tau * w));
        let l = mul(c, p);
        1.0 / ((1.0 + l.0).powi(2) + l.1.powi(2)).sqrt()
    };
    let points = 7 * 20_000;
    let w_at = |k: usize| 10f64.powf(-3.0 + 7.0 * k as f64 / points as f64);
    let best = (0..=points)
        .max_by(|&a, &b| sensitivity(w_at(a)).total_cmp(&sensitivity(w_at(b))))
        .unwrap();
    let (mut lo, mut hi) = (w_at(best.saturating_sub(1)), w_at((best + 1).min(points)));
    let g = (5f64.sqrt() - 1.0) / 2.0;
    for _ in 0..100 {
        let (a, b) = (hi - g * (hi - lo), lo + g * (hi - lo));
        if sensitivity(a) > sensitivity(b) {
            hi = b
        } else {
            lo = a
        }
    }
    sensitivity(0.5 * (lo + hi))
}
