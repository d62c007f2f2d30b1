//! The robustness/performance front: a short front on the flight suite, its
//! file read back, and `report --check`'s checks of it.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use quadtune_sim::{Axis, flight_scenario};
use quadtune_tune::front::{self, Front, FrontFile, MsLimit};
use quadtune_tune::objective::TuningSettings;
use quadtune_tune::request::TuningRequest;
use quadtune_tune::search::Silent;

fn template(budget: usize) -> TuningRequest {
    let scenario = Arc::new(flight_scenario());
    let settings = TuningSettings::of(&scenario, "scenarios/flight.json".as_ref()).unwrap();
    let mut t = TuningRequest::defaults(scenario, "scenarios/flight.json", settings);
    t.plan.budget = Some(budget);
    t
}

#[test]
fn ms_limits_parse_and_refuse() {
    assert_eq!("1.4".parse::<MsLimit>(), Ok(MsLimit::Value(1.4)));
    assert_eq!(" paper".parse::<MsLimit>(), Ok(MsLimit::Paper));
    for bad in ["1", "0.5", "inf", "nan", "papers", ""] {
        assert!(bad.parse::<MsLimit>().is_err(), "{bad:?}");
    }
}

#[test]
fn a_short_front_holds_its_limits_and_reads_back_checked() {
    let t = template(1600);
    let limits = [MsLimit::Value(2.5), MsLimit::Paper];
    let stop = Arc::new(AtomicBool::new(false));
    let f = front::front(&t, &[Axis::Yaw], &limits, Arc::new(Silent), stop, &|_| {}).unwrap();
    assert_eq!(f.points.len(), 2);
    let paper = f.paper(Axis::Yaw).unwrap();
    // The paper yaw loop: Ms 2.26 nominal, larger on the worst of the 8 draws.
    assert!(paper.ms > 2.258 && paper.ms < 2.5, "{}", paper.ms);
    assert_eq!(f.points[1].ms_limit, paper.ms, "`paper` is its own Ms");
    for p in &f.points {
        assert!(p.score.ms <= p.ms_limit, "{p:?}");
        assert!(p.rollouts <= 1600);
    }
    // Both searches start inside their limit (the paper gains) and improve on it.
    for p in &f.points {
        assert!(p.score.j_step + p.score.j_reg < paper.j_step + paper.j_reg);
    }
    // The file reads back as the same front, and its claims recompute.
    let text = f.to_file(&t, 1600).to_text();
    let file = FrontFile::from_json(&text, "front.json".as_ref()).unwrap();
    let back = Front::of_file(&file);
    assert_eq!(back.points, f.points);
    assert_eq!(back.paper, f.paper);
    let failures = front::check("front.json", &back, &t, 1e-9);
    // Only a point that fails to dominate the paper gains may be named.
    assert!(
        failures.iter().all(|m| m.contains("do not both beat")),
        "{failures:?}"
    );
    // An edited claim is named with its axis, limit and quantity.
    let mut edited = back.clone();
    edited.points[0].score.j_reg *= 0.9;
    let failures = front::check("front.json", &edited, &t, 1e-9);
    assert!(
        failures
            .iter()
            .any(|m| m.starts_with("front.json: yaw at Ms limit 2.5: claims j_reg")),
        "{failures:?}"
    );
    // A point whose gains break its limit is named.
    let mut loose = back;
    loose.points[0].ms_limit = 1.2;
    let failures = front::check("front.json", &loose, &t, 1e-9);
    assert!(
        failures.iter().any(|m| m.contains("breaks it")),
        "{failures:?}"
    );
}
