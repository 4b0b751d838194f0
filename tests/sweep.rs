//! An experiment split by environment and merged equals one run, through memory and through the
//! part JSON; parts that leave out or repeat environments, or come from another configuration,
//! are refused.

use permap::sim::{ExperimentConfig, ExperimentPart, Method, TaskSelection, merge, simulate, simulate_envs};

fn config() -> ExperimentConfig {
    ExperimentConfig {
        task: TaskSelection::All,
        envs: 5,
        steps: 3,
        seed: 21,
        methods: vec![Method::Basic, Method::Complete],
        candidates: 30,
        plots: false,
        ..ExperimentConfig::default()
    }
}

fn error_of(r: permap::Result<impl std::fmt::Debug>) -> String {
    r.expect_err("expected an error").to_string()
}

#[test]
fn parts_merged_in_any_order_equal_one_run() {
    let cfg = config();
    let whole = simulate(&cfg, None).unwrap();
    let parts = vec![
        simulate_envs(&cfg, 3..5, None).unwrap(),
        simulate_envs(&cfg, 0..2, None).unwrap(),
        simulate_envs(&cfg, 2..3, None).unwrap(),
    ];
    let merged = merge(parts).unwrap();
    assert_eq!(merged.records, whole.records);
    assert_eq!(merged.traces, whole.traces);
    assert_eq!(merged.worlds, whole.worlds);
    assert_eq!(merged.summary, whole.summary);
    assert_eq!(merged.summary.to_json().to_string(), whole.summary.to_json().to_string());
    assert_eq!(permap::testkit::sim::steps_csv(&merged.records), permap::testkit::sim::steps_csv(&whole.records));
    // The summary depends on every environment: a part alone summarises differently.
    let alone = merge(vec![simulate_envs(&ExperimentConfig { envs: 2, ..cfg.clone() }, 0..2, None).unwrap()]).unwrap();
    assert_ne!(alone.summary.to_json(), whole.summary.to_json());
}

#[test]
fn a_part_survives_its_json_to_the_bit() {
    let cfg = config();
    let part = simulate_envs(&cfg, 0..2, None).unwrap();
    let back = ExperimentPart::from_json(&cfg, &part.to_json()).unwrap();
    assert_eq!(back, part);
    let rest = ExperimentPart::from_json(&cfg, &simulate_envs(&cfg, 2..5, None).unwrap().to_json()).unwrap();
    assert_eq!(merge(vec![back, rest]).unwrap().records, simulate(&cfg, None).unwrap().records);
}

#[test]
fn gaps_overlaps_and_other_configurations_are_refused() {
    let cfg = config();
    let a = simulate_envs(&cfg, 0..2, None).unwrap();
    let b = simulate_envs(&cfg, 1..4, None).unwrap();
    let c = simulate_envs(&cfg, 4..5, None).unwrap();
    assert_eq!(error_of(merge(vec![a.clone(), c.clone()])), "invalid request: environments 2..4 are in no part");
    assert_eq!(
        error_of(merge(vec![a.clone(), b.clone(), c.clone()])),
        "invalid request: environments 1..2 are in more than one part"
    );
    assert_eq!(error_of(merge(vec![a.clone()])), "invalid request: environments 2..5 are in no part");
    assert_eq!(error_of(merge(Vec::new())), "invalid request: no experiment parts to merge");
    let other = ExperimentConfig { seed: 22, ..cfg.clone() };
    let d = simulate_envs(&other, 2..5, None).unwrap();
    assert!(error_of(merge(vec![a.clone(), d.clone()])).contains("another configuration"));
    let read = error_of(ExperimentPart::from_json(&cfg, &d.to_json()));
    assert!(read.contains("config.seed is 21 here and 22 in the part"), "{read}");
    assert!(error_of(simulate_envs(&cfg, 4..6, None)).contains("environments 4..6: expected a non-empty range within 0..5"));
    assert!(error_of(simulate_envs(&cfg, 2..2, None)).contains("non-empty range"));
    let bad = error_of(ExperimentPart::from_json(&cfg, r#"{"format": "permap experiment part", "version": 1}"#));
    assert!(bad.starts_with("invalid request: experiment part: "), "{bad}");
}
