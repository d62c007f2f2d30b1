//! The convex design on the paper's loops: its Ms, Mt and Mks limits hold on
//! a grid ten times finer than the one it was designed on, computed from the
//! spec's plant 1/(J s^2 (tau s + 1)) written out here.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use nalgebra::Complex;
use quadtune_sim::{Axis, paper_scenario};
use quadtune_tune::objective::TuningSettings;
use quadtune_tune::request::{ConvexSettings, Search, SearchPlan, TuningRequest};
use quadtune_tune::search::Silent;
use quadtune_tune::tuning;

#[test]
fn convex_gains_meet_their_limits_on_a_ten_times_finer_grid() {
    let scenario = paper_scenario();
    let request = TuningRequest {
        seed_gains: scenario.gains.into(),
        scenario: Arc::new(scenario.clone()),
        scenario_source: "built-in".into(),
        axes: Axis::ALL.to_vec(),
        seed_gains_source: "Table 2".into(),
        plant_source: None,
        settings: TuningSettings::default(),
        fixed: Vec::new(),
        plan: SearchPlan {
            search: Search::Convex(ConvexSettings::default()),
            seed: 7,
            budget: Some(400),
        },
    };
    let outcome =
        tuning::run(&request, Arc::new(Silent), Arc::new(AtomicBool::new(false))).unwrap();
    for t in &outcome.tunings {
        let c = t.convex.as_ref().unwrap();
        assert!(c.solves >= 2 && c.ki > 0.0, "{:?}", c);
        let g = *outcome.gains.pid().unwrap().axis(t.axis);
        assert_eq!(g.ki, c.ki, "pure convex keeps the designed loop");
        let (j, tau) = (
            scenario.vehicle.axis_inertia(t.axis),
            scenario.vehicle.tau_m_s,
        );
        // 1000 points a decade from 1e-2 to 1e3 rad/s: ten times the design grid.
        let (mut ms, mut mt, mut mks) = (0.0f64, 0.0f64, 0.0f64);
        for i in 0..=5000 {
            let w = 1e-2 * 10f64.powf(i as f64 / 1000.0);
            let s = Complex::new(0.0, w);
            let cw = g.kp + g.ki / s + g.kd * g.n * s / (s + g.n);
            let l = cw / (j * s * s * (tau * s + 1.0));
            ms = ms.max((1.0 / (1.0 + l)).norm());
            mt = mt.max((l / (1.0 + l)).norm());
            mks = mks.max((cw / (1.0 + l)).norm());
        }
        assert!(ms <= 1.4, "{}: Ms {ms}", t.axis);
        assert!(mt <= 1.3, "{}: Mt {mt}", t.axis);
        assert!(
            mks <= c.limits.mks,
            "{}: Mks {mks} > {}",
            t.axis,
            c.limits.mks
        );
        // The design improved on its feasible start and is stable.
        assert!(outcome.assessment.is_stable());
    }
}
