//! Scenario files: every shipped file parses and flies, and each kind of bad
//! input is refused with the file, the field path and the reason.

use std::path::Path;

use quadtune_sim::{Axis, Draw, RolloutSpec, RolloutStatus, Scenario, run};

/// The scenario files of scenarios/ (the sweep plans beside them are
/// quadtune-sweep's to check).
fn shipped() -> Vec<std::path::PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios");
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .filter(|p| {
            let text = std::fs::read_to_string(p).unwrap();
            !text.contains("\"schema\": \"quadtune.sweep/1\"")
        })
        .collect();
    files.sort();
    files
}

#[test]
fn every_shipped_scenario_parses_and_flies() {
    let files = shipped();
    assert!(files.len() >= 2, "{files:?}");
    for path in files {
        let s = Scenario::from_file(&path).unwrap_or_else(|e| panic!("{e}"));
        let draw = if s.monte_carlo.uncertainty.is_active() {
            Draw::Sample(0)
        } else {
            Draw::Nominal
        };
        for i in 0..s.cases.len() {
            let spec = RolloutSpec::new(&s, i, s.gains, draw, s.monte_carlo.seed);
            let report = run(&spec, &mut ());
            assert_eq!(
                report.status,
                RolloutStatus::Completed,
                "{} {}",
                path.display(),
                s.cases[i].name
            );
        }
    }
}

#[test]
fn robust_suite_is_what_its_issue_asks_for() {
    let s =
        Scenario::from_json(quadtune_sim::ROBUST_SCENARIO_JSON, "robust.json".as_ref()).unwrap();
    assert_eq!(s.monte_carlo.samples, 16);
    assert_eq!(s.monte_carlo.draws()[0], Draw::Nominal);
    let u = s.monte_carlo.uncertainty;
    for f in [u.mass, u.ix, u.iy, u.iz, u.thrust_coeff, u.drag_coeff] {
        assert_eq!(f, 0.15);
    }
    // Steps without gusts, and a separate gust case per axis; noise on all.
    for case in &s.cases {
        assert!(case.noise.is_active(), "{}", case.name);
        assert_eq!(
            case.disturbances.is_empty(),
            case.regulation.is_none(),
            "{}",
            case.name
        );
    }
    for axis in Axis::ALL {
        assert_eq!(s.cases.iter().filter(|c| c.step(axis).is_some()).count(), 1);
        assert_eq!(
            s.cases
                .iter()
                .filter(|c| c.regulates(axis).is_some())
                .count(),
            1
        );
    }
    // Draws stay inside +/-15 % and differ from each other.
    let (a, b) = (s.plant(Draw::Sample(0), 1), s.plant(Draw::Sample(1), 1));
    assert_ne!(a.mass_kg, b.mass_kg);
    for v in [a, b] {
        assert!((v.mass_kg / 1.34 - 1.0).abs() <= 0.15 + 1e-12);
        assert_eq!(v.tau_m_s, 0.15);
    }
}

/// The paper scenario's text with `edit` applied to its JSON value.
fn edited(edit: impl FnOnce(&mut serde_json::Value)) -> String {
    let mut v: serde_json::Value = serde_json::from_str(quadtune_sim::PAPER_SCENARIO_JSON).unwrap();
    edit(&mut v);
    serde_json::to_string_pretty(&v).unwrap()
}

fn error_of(text: &str) -> String {
    Scenario::from_json(text, Path::new("bad.json"))
        .unwrap_err()
        .to_string()
}

fn assert_refused(text: &str, expected: &[&str]) {
    let err = error_of(text);
    assert!(err.starts_with("bad.json: "), "{err}");
    for e in expected {
        assert!(err.contains(e), "expected {e:?} in:\n{err}");
    }
}

#[test]
fn malformed_json_gets_its_line_and_column() {
    let text = quadtune_sim::PAPER_SCENARIO_JSON.replacen(
        "\"name\": \"paper\",",
        "\"name\": \"paper\"",
        1,
    );
    assert_refused(&text, &["(line 4, column 3)"]);
}

#[test]
fn unknown_missing_and_mistyped_fields_are_named() {
    assert_refused(
        &edited(|v| v["vehicle"]["masss_kg"] = 1.0.into()),
        &["vehicle.masss_kg: unknown field `masss_kg`"],
    );
    assert_refused(
        &edited(|v| {
            v["vehicle"].as_object_mut().unwrap().remove("tau_m_s");
        }),
        &["vehicle: missing field `tau_m_s`"],
    );
    assert_refused(
        &edited(|v| v["cases"][1]["steps"][0]["value"] = "0.2".into()),
        &["cases[1].steps[0].value: invalid type: string \"0.2\", expected f64"],
    );
    assert_refused(
        &edited(|v| v["cases"][0]["steps"][0]["axis"] = "heave".into()),
        &["cases[0].steps[0].axis: unknown variant `heave`"],
    );
}

#[test]
fn an_unknown_schema_is_refused_before_anything_else() {
    assert_refused(
        &edited(|v| v["schema"] = "quadtune.scenario/2".into()),
        &["schema: expected \"quadtune.scenario/1\", got \"quadtune.scenario/2\""],
    );
    assert_refused(
        &edited(|v| {
            v.as_object_mut().unwrap().remove("schema");
        }),
        &["schema: expected", "no schema field"],
    );
}

#[test]
fn physically_impossible_vehicles_are_refused_with_every_problem_at_once() {
    let err = error_of(&edited(|v| {
        v["vehicle"]["mass_kg"] = (-1.34).into();
        v["vehicle"]["tau_m_s"] = 0.0.into();
        v["gains"]["yaw"]["kd"] = (-1.0).into();
    }));
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(
        lines,
        [
            "bad.json: vehicle.mass_kg: must be > 0, got -1.34",
            "bad.json: vehicle.tau_m_s: must be > 0, got 0",
            "bad.json: gains.yaw.kd: must be >= 0, got -1",
        ]
    );
}

#[test]
fn a_vehicle_that_cannot_hover_with_its_omega_max_is_refused() {
    // Omega_0 = sqrt(1.34 * 9.81 / (4 * 3.1e-6)) = 1029.62 rad/s.
    assert_refused(
        &edited(|v| v["vehicle"]["omega_max_rad_s"] = 1000.0.into()),
        &[
            "vehicle.omega_max_rad_s: the vehicle cannot hover",
            "1029.62 rad/s",
        ],
    );
    assert_refused(
        &edited(|v| {
            v["monte_carlo"] = serde_json::json!({"samples": 4, "uncertainty": {"mass": 0.8, "thrust_coeff": 0.8}});
        }),
        &[
            "monte_carlo.uncertainty: the heaviest, weakest draw",
            "cannot hover",
        ],
    );
}

#[test]
fn inconsistent_times_and_cases_are_refused() {
    assert_refused(
        &edited(|v| v["cases"][0]["steps"][0]["time_s"] = 12.0.into()),
        &["cases[0].steps[0].time_s: must be in [0, duration_s = 10) s, got 12"],
    );
    assert_refused(
        &edited(|v| v["cases"][0]["duration_s"] = 10.0005.into()),
        &["cases[0].duration_s: must be a whole number of control periods"],
    );
    assert_refused(
        &edited(|v| v["simulation"]["control_hz"] = 0.0.into()),
        &["simulation.control_hz: must be in (0, 1000000], got 0"],
    );
    assert_refused(
        &edited(|v| v["simulation"]["substeps"] = 0.into()),
        &["simulation.substeps: must be in [1, 100], got 0"],
    );
    assert_refused(
        &edited(|v| v["simulation"]["substeps"] = 4_000_000_000u32.into()),
        &["simulation.substeps: must be in [1, 100], got 4000000000"],
    );
    assert_refused(
        &edited(|v| v["cases"][1]["name"] = "roll-step".into()),
        &["cases[1].name: duplicate case name \"roll-step\""],
    );
    assert_refused(
        &edited(|v| v["cases"][0]["name"] = "a/b".into()),
        &["cases[0].name: must be non-empty letters"],
    );
    assert_refused(
        &edited(|v| v["cases"][0]["steps"][0]["value"] = 2.0.into()),
        &["cases[0].steps[0].value: a roll reference must be within +/- pi/2 rad"],
    );
    assert_refused(
        &edited(|v| v["cases"] = serde_json::json!([])),
        &["cases: a scenario needs at least one case"],
    );
    assert_refused(
        &edited(|v| {
            v["cases"][0]["disturbances"] = serde_json::json!([{"kind": "force", "axis": "roll", "start_s": 20.0, "duration_s": -1.0, "magnitude": 1.0}]);
        }),
        &[
            "cases[0].disturbances[0].axis: a force acts along x, y or z",
            "cases[0].disturbances[0].start_s: must be in [0, duration_s = 10) s, got 20",
            "cases[0].disturbances[0].duration_s: must be > 0, got -1",
        ],
    );
    assert_refused(
        &edited(|v| v["cases"][0]["noise"] = serde_json::json!({"roll_rad": -0.1})),
        &["cases[0].noise.roll_rad: must be >= 0, got -0.1"],
    );
}

/// A name goes into results and parameter-file comments: a line break in
/// it could start a parameter row (issue 28), so the reader refuses it.
#[test]
fn a_name_with_a_control_character_is_refused() {
    for name in [
        "x\n1\t1\tMC_ROLL_P\t9\t9",
        "a\rb",
        "tab\there",
        "nul\u{0}",
        "ls\u{2028}",
    ] {
        assert_refused(
            &edited(|v| v["name"] = name.into()),
            &["name: must not hold the control character"],
        );
    }
    assert_refused(
        &edited(|v| v["name"] = " ".into()),
        &["name: must not be empty"],
    );
    assert_refused(
        &edited(|v| v["name"] = "n".repeat(201).into()),
        &["name: must be at most 200 characters, got 201"],
    );
    assert_refused(
        &edited(|v| v["description"] = "a\u{1b}[2Jb".into()),
        &["description: must not hold the control character '\\u{1b}'"],
    );
    // A description may run over lines, and a name may be any other text.
    let ok = edited(|v| {
        v["name"] = "Flügel 2 (X-frame)".into();
        v["description"] = "two\nlines\tand a tab".into();
    });
    Scenario::from_json(&ok, Path::new("ok.json")).unwrap();
}

#[test]
fn the_flight_suite_has_four_steps_four_gusts_and_eight_common_draws() {
    let s = quadtune_sim::flight_scenario();
    let names: Vec<&str> = s.cases.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "roll-step",
            "pitch-step",
            "yaw-step",
            "altitude-step",
            "roll-gust",
            "pitch-gust",
            "yaw-gust",
            "altitude-gust"
        ]
    );
    let roll = s.case("roll-gust").unwrap();
    let reg = roll.regulates(Axis::Roll).unwrap();
    assert_eq!(reg.scale(), 0.2, "defaults to the roll step");
    assert_eq!(roll.first_disturbance_s(), Some(0.5));
    assert!(roll.steps.is_empty());
    // Spec 4c: the pulse, and the offset that only integral action removes.
    let before = roll.external_at(0.499).torque_n_m[0];
    let pulse = roll.external_at(0.75).torque_n_m[0];
    let between = roll.external_at(2.0).torque_n_m[0];
    let offset = roll.external_at(7.9).torque_n_m[0];
    assert_eq!((before, pulse, between, offset), (0.0, 0.05, 0.0, 0.01));
    let alt = s.case("altitude-gust").unwrap();
    assert_eq!(alt.regulates(Axis::Altitude).unwrap().scale(), 1.0);
    assert_eq!(alt.external_at(0.6).force_n[2], -2.0);
    assert_eq!(alt.external_at(5.0).force_n[2], -0.5);
    // Eight draws, the nominal vehicle first, +/-5 % on the others.
    let draws = s.monte_carlo.draws();
    assert_eq!(draws.len(), 8);
    assert_eq!(draws[0], Draw::Nominal);
    assert_eq!(s.plant(draws[0], s.monte_carlo.seed), s.vehicle);
    for &d in &draws[1..] {
        let v = s.plant(d, s.monte_carlo.seed);
        assert_ne!(v, s.vehicle);
        for (got, nominal) in [
            (v.mass_kg, s.vehicle.mass_kg),
            (v.ix_kg_m2, s.vehicle.ix_kg_m2),
            (v.tau_m_s, s.vehicle.tau_m_s),
        ] {
            assert!((got / nominal - 1.0).abs() <= 0.05 + 1e-12);
        }
        assert_eq!(v.i_rotor_kg_m2, s.vehicle.i_rotor_kg_m2);
    }
}

#[test]
fn a_bad_regulation_case_is_refused_with_its_field() {
    let gust = serde_json::json!({
        "name": "roll-gust",
        "duration_s": 8.0,
        "disturbances": [{"kind": "torque", "axis": "roll", "start_s": 0.5, "magnitude": 0.05}],
        "regulation": {"axis": "roll"}
    });
    let with = |edit: &dyn Fn(&mut serde_json::Value)| {
        let mut g = gust.clone();
        edit(&mut g);
        edited(|v| v["cases"].as_array_mut().unwrap().push(g))
    };
    // As written it is valid.
    Scenario::from_json(&with(&|_| {}), Path::new("ok.json")).unwrap();
    assert_refused(
        &with(&|g| g["steps"] = serde_json::json!([{"axis": "roll", "time_s": 1.0, "value": 0.1}])),
        &["cases[4].steps: a regulation case holds every reference at hover: it has no steps"],
    );
    assert_refused(
        &with(&|g| g["disturbances"] = serde_json::json!([])),
        &["cases[4].disturbances: a regulation case needs at least one disturbance"],
    );
    assert_refused(
        &with(&|g| g["regulation"]["scale"] = serde_json::json!(-0.2)),
        &["cases[4].regulation.scale: must be > 0, got -0.2"],
    );
    assert_refused(
        &with(&|g| g["regulation"]["axis"] = serde_json::json!("heave")),
        &["cases[4].regulation.axis: unknown variant `heave`"],
    );
}

#[test]
fn the_star_moves_one_parameter_to_either_end_of_its_range() {
    let s = quadtune_sim::flight_scenario();
    let star = s.monte_carlo.uncertainty.star();
    // Seven uncertain parameters (i_rotor is not), two ends each.
    assert_eq!(star.len(), 14);
    let v = s.vehicle;
    let scales = |p: &quadtune_sim::Vehicle| {
        [
            p.mass_kg / v.mass_kg,
            p.ix_kg_m2 / v.ix_kg_m2,
            p.iy_kg_m2 / v.iy_kg_m2,
            p.iz_kg_m2 / v.iz_kg_m2,
            p.thrust_coeff / v.thrust_coeff,
            p.drag_coeff / v.drag_coeff,
            p.tau_m_s / v.tau_m_s,
            p.i_rotor_kg_m2 / v.i_rotor_kg_m2,
        ]
    };
    for (k, &d) in star.iter().enumerate() {
        let got = scales(&s.plant(d, s.monte_carlo.seed));
        for (p, &x) in got.iter().enumerate() {
            let want = if p == k / 2 {
                if k.is_multiple_of(2) { 0.95 } else { 1.05 }
            } else {
                1.0
            };
            assert!((x - want).abs() < 1e-12, "corner {k}, parameter {p}: {x}");
        }
    }
}

#[test]
fn each_random_draw_moves_a_gust_cases_offset_in_a_stratum_of_its_own() {
    let s = quadtune_sim::flight_scenario();
    let seed = s.monte_carlo.seed;
    let timing = s.monte_carlo.disturbance_timing_s;
    assert_eq!(timing, 0.5);
    assert_eq!(s.disturbance_shift_s(Draw::Nominal, seed), 0.0);
    assert_eq!(s.disturbance_shift_s(Draw::Star(3), seed), 0.0);
    // Seven random draws: one in each seventh of [-0.5, 0.5] s.
    let draws = s.monte_carlo.draws();
    let shifts: Vec<f64> = draws[1..]
        .iter()
        .map(|&d| s.disturbance_shift_s(d, seed))
        .collect();
    for (i, shift) in shifts.iter().enumerate() {
        let lo = -timing + 2.0 * timing * i as f64 / 7.0;
        assert!(
            (lo..lo + 2.0 * timing / 7.0).contains(shift),
            "draw {i}: {shift}"
        );
    }
    // A moved draw flies the case with its offset started `shift` later,
    // and the pulse where it was; the vehicle draw is the one it was.
    let case = s.cases.iter().position(|c| c.name == "pitch-gust").unwrap();
    let draw = draws[3];
    let shift = shifts[2];
    let mut edited = s.clone();
    edited.monte_carlo.disturbance_timing_s = 0.0;
    let offset = &mut edited.cases[case].disturbances[1];
    assert_eq!(offset.start_s, 3.0);
    offset.start_s += shift;
    assert_eq!(s.plant(draw, seed), edited.plant(draw, seed));
    let fly = |sc: &Scenario| {
        let mut tr = quadtune_sim::Trajectory::default();
        let report = run(&RolloutSpec::new(sc, case, sc.gains, draw, seed), &mut tr);
        (report, tr.rows)
    };
    let (moved, moved_rows) = fly(&s);
    let (by_hand, by_hand_rows) = fly(&edited);
    assert_eq!(moved, by_hand);
    assert!(moved_rows == by_hand_rows, "shift {shift}");
    let (unmoved, unmoved_rows) = {
        let mut still = s.clone();
        still.monte_carlo.disturbance_timing_s = 0.0;
        fly(&still)
    };
    assert_eq!(unmoved.status, RolloutStatus::Completed);
    assert!(unmoved_rows != moved_rows, "the shift moves something");
}

#[test]
fn a_disturbance_timing_that_moves_an_offset_out_of_its_case_is_refused() {
    let flight = |timing: serde_json::Value| {
        let mut v: serde_json::Value =
            serde_json::from_str(quadtune_sim::FLIGHT_SCENARIO_JSON).unwrap();
        v["monte_carlo"]["disturbance_timing_s"] = timing;
        serde_json::to_string_pretty(&v).unwrap()
    };
    assert_refused(
        &flight((-0.1).into()),
        &["monte_carlo.disturbance_timing_s: must be in [0, 100000], got -0.1"],
    );
    assert_refused(
        &flight(1e300.into()),
        &["monte_carlo.disturbance_timing_s: must be in [0, 100000], got 1e300"],
    );
    assert_refused(
        &flight("0.5".into()),
        &["monte_carlo.disturbance_timing_s: invalid type: string \"0.5\", expected f64"],
    );
    // 2.6 s early, the offset from 3.0 s would come before the pulse at 0.5 s.
    assert_refused(
        &flight(2.6.into()),
        &[
            "monte_carlo.disturbance_timing_s: moved by +/- 2.6 s, cases[4].disturbances[1] \
             (from 3 s) would start before the case's first disturbance (0.5 s)",
            "cases[7].disturbances[1]",
        ],
    );
    assert!(Scenario::from_json(&flight(2.5.into()), Path::new("ok.json")).is_ok());
}

proptest::proptest! {
    #![proptest_config(proptest::test_runner::Config::with_cases(64))]
    /// The shipped flight suite with its timing and one gust case's offset
    /// start mutated: the reader never panics, and it accepts exactly the
    /// files whose every moved offset stays at or after its case's pulse
    /// and before its end, each moved draw inside +/- the timing; otherwise
    /// it names the field.
    #[test]
    fn a_mutated_flight_suite_is_read_or_refused_by_its_field(
        timing in proptest::prop_oneof![0.0..4.0f64, -1.0..0.0f64, 1e4..1e6f64],
        case in 4usize..8,
        start in 0.0..7.9f64,
    ) {
        let mut v: serde_json::Value =
            serde_json::from_str(quadtune_sim::FLIGHT_SCENARIO_JSON).unwrap();
        v["monte_carlo"]["disturbance_timing_s"] = timing.into();
        v["cases"][case]["disturbances"][1]["start_s"] = start.into();
        let text = serde_json::to_string(&v).unwrap();
        // Each gust case: the pulse at 0.5 s, the offset at 3.0 s (the
        // mutated one at `start`); whichever is later moves.
        let fits = |offset: f64| {
            let (first, later) = (offset.min(0.5), offset.max(0.5));
            later == first || (later - timing >= first && later + timing < 8.0)
        };
        let ok = (0.0..=1e5).contains(&timing)
            && (timing == 0.0 || (fits(start) && fits(3.0)));
        match Scenario::from_json(&text, Path::new("m.json")) {
            Ok(s) => {
                proptest::prop_assert!(ok, "accepted {timing} {start}");
                for d in s.monte_carlo.draws() {
                    let shift = s.disturbance_shift_s(d, s.monte_carlo.seed);
                    proptest::prop_assert!(shift.abs() <= timing);
                }
            }
            Err(e) => {
                proptest::prop_assert!(!ok, "refused {timing} {start}: {e}");
                proptest::prop_assert!(e.to_string().contains("monte_carlo.disturbance_timing_s"), "{e}");
            }
        }
    }

    /// The shipped flight suite with its name, description and substeps
    /// mutated (any characters, controls and line separators among them,
    /// up to 300 of them; substeps up to 4e9): the reader never panics,
    /// accepts exactly what an independent oracle allows, and otherwise
    /// names the field.
    #[test]
    fn a_flight_suite_with_a_mutated_name_description_or_substeps_is_read_or_refused(
        name in proptest::collection::vec(
            proptest::prop_oneof![
                proptest::char::range(' ', '~'),
                proptest::char::range('\u{0}', '\u{1f}'),
                proptest::sample::select(vec!['\u{7f}', '\u{85}', '\u{2028}', '\u{2029}', 'é', '語']),
            ],
            0..300,
        ),
        description in proptest::collection::vec(
            proptest::prop_oneof![
                proptest::char::range(' ', '~'),
                proptest::sample::select(vec!['\n', '\t', '\r', '\u{1b}', '\u{2028}']),
            ],
            0..40,
        ),
        substeps in proptest::prop_oneof![0u32..=120, 100u32..=u32::MAX],
    ) {
        let (name, description): (String, String) =
            (name.into_iter().collect(), description.into_iter().collect());
        let mut v: serde_json::Value =
            serde_json::from_str(quadtune_sim::FLIGHT_SCENARIO_JSON).unwrap();
        v["name"] = name.clone().into();
        v["description"] = description.clone().into();
        v["simulation"]["substeps"] = substeps.into();
        let text = serde_json::to_string(&v).unwrap();
        let bad = |c: char, multiline: bool| {
            !(multiline && (c == '\n' || c == '\t'))
                && (c.is_control() || c == '\u{2028}' || c == '\u{2029}')
        };
        let name_ok = !name.trim().is_empty()
            && name.chars().count() <= 200
            && !name.chars().any(|c| bad(c, false));
        let description_ok = !description.chars().any(|c| bad(c, true));
        let substeps_ok = (1..=100).contains(&substeps);
        match Scenario::from_json(&text, Path::new("m.json")) {
            Ok(_) => proptest::prop_assert!(
                name_ok && description_ok && substeps_ok,
                "accepted {name:?} {description:?} {substeps}"
            ),
            Err(e) => {
                let e = e.to_string();
                proptest::prop_assert_eq!(!name_ok, e.contains("name: must"), "{}", e);
                proptest::prop_assert_eq!(!description_ok, e.contains("description: must"), "{}", e);
                proptest::prop_assert_eq!(!substeps_ok, e.contains("simulation.substeps: must"), "{}", e);
            }
        }
    }

    /// The shipped x500 suite with spec 7's fields mutated: its delay and
    /// loop rate (a delay line of more than 1000 periods is refused), its
    /// gyro's noise density, its tones (how many, at what frequency) and
    /// one rotor's spin. The reader never panics, accepts exactly what an
    /// independent oracle allows, and otherwise names each bad field.
    #[test]
    fn an_x500_suite_with_its_flight_stack_mutated_is_read_or_refused_by_its_field(
        delay in proptest::prop_oneof![0.0..0.6f64, -0.1..0.0f64],
        hz in 100.0..4000.0f64,
        noise in proptest::prop_oneof![0.0..1.2f64, -1.0..0.0f64],
        tones in proptest::collection::vec(0.0..4000.0f64, 0..20),
        spin in proptest::sample::select(vec![1.0, -1.0, 0.0, 0.5, 2.0]),
    ) {
        let mut v: serde_json::Value =
            serde_json::from_str(quadtune_sim::X500_SCENARIO_JSON).unwrap();
        v["controller"]["delay_s"] = delay.into();
        v["simulation"]["control_hz"] = hz.into();
        v["sensors"]["gyro_noise_rad_s_sqrt_hz"] = noise.into();
        v["sensors"]["gyro_tones"] = tones
            .iter()
            .map(|&f| serde_json::json!({"freq_hz": f, "amplitude_rad_s": 0.01}))
            .collect();
        v["vehicle"]["rotors"][0]["spin"] = spin.into();
        let text = serde_json::to_string(&v).unwrap();
        let periods = (delay * hz - 1e-9).ceil();
        let delay_ok = (0.0..=0.5).contains(&delay) && periods <= 1000.0;
        let noise_ok = (0.0..=1.0).contains(&noise);
        let tones_ok = tones.len() <= 16 && tones.iter().all(|&f| f > 0.0 && f < hz / 2.0);
        let spin_ok = spin == 1.0 || spin == -1.0;
        match Scenario::from_json(&text, Path::new("m.json")) {
            Ok(_) => proptest::prop_assert!(
                delay_ok && noise_ok && tones_ok && spin_ok,
                "accepted {delay} {hz} {noise} {tones:?} {spin}"
            ),
            Err(e) => {
                let e = e.to_string();
                proptest::prop_assert_eq!(!delay_ok, e.contains("controller.delay_s"), "{}", e);
                proptest::prop_assert_eq!(!noise_ok, e.contains("sensors.gyro_noise_rad_s_sqrt_hz"), "{}", e);
                proptest::prop_assert_eq!(!tones_ok, e.contains("sensors.gyro_tones"), "{}", e);
                proptest::prop_assert_eq!(!spin_ok, e.contains("vehicle.rotors[0].spin"), "{}", e);
            }
        }
    }

    /// One of the x500's CA_ROTORn_KM mutated: PX4's allocation is built
    /// when the file is read, and a value outside PX4's range [-1, 1] is
    /// refused there, naming the field; nothing panics.
    #[test]
    fn an_x500_allocation_with_a_mutated_km_is_read_or_refused(km in -3.0..3.0f64) {
        let mut v: serde_json::Value =
            serde_json::from_str(quadtune_sim::X500_SCENARIO_JSON).unwrap();
        v["controller"]["allocation"][2]["km"] = km.into();
        let text = serde_json::to_string(&v).unwrap();
        match Scenario::from_json(&text, Path::new("m.json")) {
            Ok(_) => proptest::prop_assert!(km.abs() <= 1.0, "accepted km {km}"),
            Err(e) => {
                proptest::prop_assert!(km.abs() > 1.0, "refused km {km}: {e}");
                proptest::prop_assert!(e.to_string().contains("controller.allocation"), "{e}");
            }
        }
    }
}
