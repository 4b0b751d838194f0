//! Calibration: the measurement log round-trips and rejects bad lines by line and field,
//! the fit recovers known parameters, `psi_power` acts as documented, and the Calibrated method runs
//! beside the others without changing them.

mod common;

use std::io::Cursor;
use std::path::Path;

use common::s;
use permap::calibrate::{BOUNDS, FitOptions, MeasurementLog, Observation, Truth, fit_log, parse_factors};
use permap::model::ekf;
use permap::sim::{ExperimentConfig, Method, TaskSelection};
use permap::testkit::calibrate::{evaluator_log_psi, factors_with, paper_theta, reduce, theta_of};
use permap::{BackendChoice, Evaluator, PermapError, Scene, Task, Viewpoint};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

fn small(steps: usize) -> ExperimentConfig {
    ExperimentConfig { steps, plots: false, backend: BackendChoice::Cpu, ..ExperimentConfig::default() }
}

fn read(text: &str) -> permap::Result<MeasurementLog> {
    MeasurementLog::read(Cursor::new(text.as_bytes()), "log.jsonl", Path::new("."))
}

#[test]
fn simulated_logs_round_trip_through_json_lines() {
    for task in [Task::Metric, Task::Semantic] {
        let log = permap::sim::training_log(&small(6), task, 2, 7).unwrap();
        assert!(log.measurements.len() > 5, "{task}: {} measurements", log.measurements.len());
        assert!(log.measurements.iter().all(|m| m.truth.is_some() && m.task == task));
        let mut bytes = Vec::new();
        log.write(&mut bytes).unwrap();
        let back = read(std::str::from_utf8(&bytes).unwrap()).unwrap();
        assert_eq!(back, log, "{task}");
    }
}

/// A valid two-line log (header and scene) with `measurement` as the third line.
fn with_measurement(measurement: &str) -> String {
    let scene = r#"{"dims":2,"targets":[{"position":[5,5],"radius":0.25,"covariance":[[0.25,0],[0,0.25]],"class_probs":[0.5,0.3,0.2]}],"occluders":[{"position":[3,5],"radius":0.4}]}"#;
    format!(
        "{{\"kind\":\"header\",\"format\":\"permap-measurement-log\",\"version\":1}}\n{{\"kind\":\"scene\",\"id\":\"s0\",\"scene\":{scene}}}\n{measurement}\n"
    )
}

const GOOD: &str = r#"{"kind":"measurement","task":"metric","scene":"s0","run":"r","step":1,"target":0,"view":{"position":[1,5],"heading":0},"estimate":{"position":[5,5],"covariance":[[0.25,0],[0,0.25]]},"z":{"range":4.1,"bearing":0.02},"truth":{"position":[5.1,5]}}"#;

#[test]
fn a_hand_written_log_reads() {
    let log = read(&with_measurement(GOOD)).unwrap();
    assert_eq!(log.measurements.len(), 1);
    let m = &log.measurements[0];
    assert_eq!(m.z, Observation::RangeBearing { range: 4.1, bearing: 0.02, elevation: 0.0 });
    assert_eq!(m.truth, Some(Truth::Position(permap::Vec3::new(5.1, 5.0, 0.0))));
    assert_eq!(m.scene.occluders.len(), 1);
    // A range below 0 (Gaussian noise close to a target: the simulator writes such) reads too.
    let log = read(&with_measurement(&GOOD.replace("\"range\":4.1", "\"range\":-0.02"))).unwrap();
    assert!(matches!(log.measurements[0].z, Observation::RangeBearing { range, .. } if range == -0.02));
}

fn log_error(text: &str) -> (usize, String, String) {
    match read(text) {
        Err(PermapError::Log { source_name, line, field, message }) => {
            assert_eq!(source_name, "log.jsonl");
            (line, field, message)
        }
        Err(e) => panic!("expected a log error, got {e}"),
        Ok(_) => panic!("the bad log was read"),
    }
}

#[test]
fn bad_logs_name_the_line_and_the_field() {
    let cases: Vec<(String, usize, &str)> = vec![
        ("".into(), 1, "(file)"),
        ("{\"kind\":\"scene\",\"id\":\"a\",\"scene\":{}}\n".into(), 1, "kind"),
        ("{\"kind\":\"header\",\"format\":\"permap-measurement-log\",\"version\":2}\n".into(), 1, "version"),
        ("{\"kind\":\"header\",\"format\":\"other\",\"version\":1}\n".into(), 1, "format"),
        (with_measurement("not json"), 3, "(line)"),
        (with_measurement(&GOOD.replace("\"scene\":\"s0\"", "\"scene\":\"s9\"")), 3, "scene"),
        (with_measurement(&GOOD.replace("\"step\":1", "\"step\":1,\"stpe\":2")), 3, "stpe"),
        (with_measurement(&GOOD.replace("\"range\":4.1", "\"range\":\"far\"")), 3, "z.range"),
        (with_measurement(&GOOD.replace("\"range\":4.1,", "")), 3, "z.range"),
        (with_measurement(&GOOD.replace("[[0.25,0],[0,0.25]]},\"z\"", "[[0.25,1],[1,0.25]]},\"z\"")), 3, "estimate.covariance"),
        (with_measurement(&GOOD.replace("\"target\":0", "\"target\":3")), 3, "target"),
        (with_measurement(&GOOD.replace("\"heading\":0", "\"yaw\":0")), 3, "view"),
        (with_measurement(&GOOD.replace("\"task\":\"metric\"", "\"task\":\"metrik\"")), 3, "task"),
        (with_measurement(&GOOD.replace("\"position\":[5.1,5]", "\"position\":[5.1]")), 3, "truth.position"),
        (
            with_measurement(
                r#"{"kind":"measurement","task":"semantic","scene":"s0","run":"r","step":1,"target":0,"view":{"position":[1,5],"heading":0},"estimate":{"class_probs":[0.5,0.3,0.2]},"z":{"class_probs":[0.5,0.3,0.3]}}"#,
            ),
            3,
            "z.class_probs",
        ),
        (
            with_measurement(
                r#"{"kind":"measurement","task":"semantic","scene":"s0","run":"r","step":1,"target":0,"view":{"position":[1,5],"heading":0},"estimate":{"class_probs":[0.5,0.3,0.2]},"z":{"class_probs":[0.5,0.3,0.2]},"truth":{"class":3}}"#,
            ),
            3,
            "truth.class",
        ),
    ];
    for (text, line, field) in cases {
        let (l, f, m) = log_error(&text);
        assert_eq!((l, f.as_str()), (line, field), "{text:?}: {m}");
        assert!(!m.is_empty());
    }
    // A bad scene line names the line, and the scene's own path.
    let text = with_measurement(GOOD).replace("\"radius\":0.4", "\"radius\":-0.4");
    let e = read(&text).unwrap_err().to_string();
    assert!(e.contains("line 2") && e.contains("occluders[0].radius"), "{e}");
    // The same scene id twice.
    let text = with_measurement(GOOD);
    let lines: Vec<&str> = text.lines().collect();
    let twice = [lines[0], lines[1], lines[1], lines[2]].join("\n");
    let (l, f, _) = log_error(&twice);
    assert_eq!((l, f.as_str()), (3, "id"));
}

/// The metric log of Complete's runs with every measurement redrawn from the model
/// `z = h(x) + N(0, R·Ψ(θ)^p)` (Ψ in each measurement's own scene).
fn model_log(seed: u64, theta: &[f64; 5], p: u32) -> MeasurementLog {
    let mut log = permap::sim::training_log(&small(40), Task::Metric, 6, seed).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xABCD);
    for m in &mut log.measurements {
        let mut scene = (*m.scene).clone();
        scene.factors = factors_with(&scene.factors, theta, p);
        let psi = permap::model::factors::psi(&scene, m.target, &m.view.position);
        let Some(Truth::Position(x)) = m.truth else { panic!("simulated logs have ground truth") };
        let h = ekf::measure(&m.view, &x, 2);
        let (nr, nb): (f64, f64) = (StandardNormal.sample(&mut rng), StandardNormal.sample(&mut rng));
        let s = psi.sqrt();
        m.z = Observation::RangeBearing {
            range: h.range + s * scene.sensor.sigma_range * nr,
            bearing: h.azimuth + s * scene.sensor.sigma_bearing * nb,
            elevation: 0.0,
        };
    }
    log
}

/// The smallest `t` with `P(X > t) ≤ alpha` for `X ~ Binomial(n, p)`.
fn binomial_upper(n: usize, p: f64, alpha: f64) -> usize {
    let mut pmf = (1.0 - p).powi(n as i32);
    let mut cdf = pmf;
    let mut t = 0;
    while 1.0 - cdf > alpha && t < n {
        pmf *= (n - t) as f64 / (t + 1) as f64 * p / (1.0 - p);
        t += 1;
        cdf += pmf;
    }
    t
}

#[test]
fn the_fit_recovers_known_parameters() {
    // Coverage of the 95% profile intervals: logs drawn from the model with known θ and p (three
    // cases, both powers) over 8 seeds. A sound interval misses its true value with probability at
    // most 5% (less where the data leave it open at a bound), so the misses of the 40 intervals
    // are at most Binomial(40, 0.05), whose 0.999 quantile is the test's bound. The same fits with
    // every closed interval halved around its estimate must exceed it (the count can fail), and
    // the families the runs meet often (occlusion, light) must get intervals the data close.
    const LEVEL: f64 = 0.95;
    let cases = [([6.0, 4.0, 2.0, 2.0, 0.3], 1u32), ([2.0, 8.0, 1.5, 1.0, 0.5], 1), ([3.0, 2.0, 3.0, 3.0, 0.2], 2)];
    let seeds: Vec<u64> = (11..19).collect();
    let (mut misses, mut halved_misses, mut intervals) = (Vec::new(), 0, 0);
    for (s, &seed) in seeds.iter().enumerate() {
        let (theta, p) = cases[s % cases.len()];
        let log = model_log(seed, &theta, p);
        let powers = if p == 1 { [true, false] } else { [false, true] };
        let options = FitOptions { level: LEVEL, held_out: 0.0, seed, intervals: true, powers, ..FitOptions::default() };
        let f = fit_log(&log, Task::Metric, &options).unwrap();
        assert_eq!((f.factors.psi_power, f.held_out, f.train), (p, 0, log.measurements.len()));
        assert!(f.log_likelihood.1 >= f.log_likelihood.0);
        for (i, fitted) in f.parameters.iter().enumerate() {
            let (lo, hi) = fitted.interval;
            assert!(lo <= fitted.value && fitted.value <= hi, "seed {seed}: {fitted:?}");
            intervals += 1;
            if !(lo <= theta[i] && theta[i] <= hi) {
                misses
                    .push(format!("seed {seed}: {} = {} outside [{lo}, {hi}] (fitted {})", fitted.name, theta[i], fitted.value));
            }
            let half = |end: f64, open: bool| if open { end } else { fitted.value + 0.5 * (end - fitted.value) };
            let (hlo, hhi) = (half(lo, fitted.at_bound.0), half(hi, fitted.at_bound.1));
            halved_misses += usize::from(!(hlo <= theta[i] && theta[i] <= hhi));
        }
        for i in [0, 1] {
            let fitted = &f.parameters[i];
            assert!(!fitted.at_bound.0 || !fitted.at_bound.1, "seed {seed}: {} is not identified", fitted.name);
            assert!(fitted.interval.1 - fitted.interval.0 < 0.8 * (BOUNDS[i].1 - BOUNDS[i].0));
        }
    }
    let bound = binomial_upper(intervals, 1.0 - LEVEL, 1e-3);
    println!("{} of {intervals} intervals miss (bound {bound}); halved: {halved_misses}\n{}", misses.len(), misses.join("\n"));
    assert!(
        misses.len() <= bound,
        "{} of {intervals} 95% intervals miss (at most {bound}):\n{}",
        misses.len(),
        misses.join("\n")
    );
    assert!(halved_misses > bound, "halved intervals miss only {halved_misses} times: the count cannot tell");
}

#[test]
fn the_fit_prefers_the_power_the_data_were_drawn_with() {
    let theta = [4.0, 3.0, 2.0, 2.0, 0.3];
    let f2 = fit_log(&model_log(21, &theta, 2), Task::Metric, &FitOptions { intervals: false, ..Default::default() }).unwrap();
    assert!(f2.log_likelihood_by_power[1] >= f2.log_likelihood_by_power[0] - 1.0, "{:?}", f2.log_likelihood_by_power);
}

#[test]
fn psi_power_raises_psi_and_is_checked() {
    let text = |p: &str| {
        format!(
            r#"{{"dims":2,"targets":[{{"position":[5,5],"radius":0.3,"covariance":[[0.5,0],[0,0.5]]}}],"occluders":[{{"position":[3,5],"radius":0.5}}],"factors":{{"psi_power":{p}}}}}"#
        )
    };
    let one = Scene::from_json_str(&text("1"), "one").unwrap();
    let two = Scene::from_json_str(&text("2"), "two").unwrap();
    assert_eq!(two.factors.psi_power, 2);
    let q = permap::Vec3::new(1.0, 5.0, 0.0);
    let (a, b) = (permap::model::factors::log_psi(&one, 0, &q), permap::model::factors::log_psi(&two, 0, &q));
    assert!(a > 0.0 && (b - 2.0 * a).abs() < 1e-12);
    // The written scene keeps the power, and the paper's scenes stay as they were.
    let written = |s: &Scene| serde_json::from_str::<serde_json::Value>(&s.to_json()).unwrap()["factors"]["psi_power"].clone();
    assert_eq!((written(&two), written(&one)), (serde_json::json!(2), serde_json::Value::Null));
    assert_eq!(Scene::from_json_str(&two.to_json(), "again").unwrap().factors, two.factors);
    let e = Scene::from_json_str(&text("3"), "three.json").unwrap_err().to_string();
    assert!(e.contains("three.json") && e.contains("factors.psi_power"), "{e}");
    // Every evaluator agrees with the reference on a scene with psi_power 2.
    let cands = [Viewpoint::planar(1.0, 5.0, 0.0), Viewpoint::planar(5.0, 1.0, 1.57)];
    let mut ev = Evaluator::new(BackendChoice::Cpu).unwrap();
    let got = ev.log_psi_candidates(&two, &cands).unwrap();
    assert!((got[0] as f64 - b).abs() < 1e-5);
    let best = ev.best(&two, &cands, Task::Metric).unwrap();
    let reference = permap::model::gain::utilities(&two, &cands, Task::Metric);
    assert!((best.utility - reference[best.index]).abs() < 1e-5);
}

#[test]
fn calibrated_runs_beside_the_other_methods_without_changing_them() {
    let dir = tempfile::tempdir().unwrap();
    let base = ExperimentConfig {
        envs: 2,
        steps: 4,
        task: TaskSelection::All,
        methods: vec![Method::Basic, Method::Complete],
        calibration: permap::sim::Calibration { train_envs: 2, ..Default::default() },
        ..small(4)
    };
    let with = ExperimentConfig { methods: vec![Method::Basic, Method::Complete, Method::Calibrated], ..base.clone() };
    let a = permap::sim::simulate(&base, None).unwrap();
    let b = permap::sim::simulate(&with, None).unwrap();
    let others: Vec<_> = b.records.iter().filter(|r| r.method != Method::Calibrated).cloned().collect();
    assert_eq!(a.records, others);
    assert!(b.records.iter().any(|r| r.method == Method::Calibrated));
    permap::sim::write_all(&b, dir.path()).unwrap();
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap()).unwrap();
    for task in ["metric", "semantic"] {
        let keys = |m: &str| json[task][m].as_object().unwrap().keys().cloned().collect::<Vec<_>>();
        assert_eq!(keys("Calibrated"), keys("Complete"), "{task}");
        // The fitted factors are recorded, and read back as a scene's factor block.
        let block = &json["config"]["calibration"][task];
        let text = serde_json::json!({ "factors": block }).to_string();
        let (_, f) = parse_factors(&text, "summary.json").unwrap();
        assert!(f.occlusion.enabled && f.light.enabled && f.redundancy.enabled);
    }
    // The training environments are not the evaluated ones.
    let train = permap::sim::Calibration::training_seed(with.seed);
    for e in 0..2 {
        for t in 0..2 {
            assert_ne!(permap::testkit::sim::world_seed(with.seed, e), permap::testkit::sim::world_seed(train, t));
        }
    }
}

#[test]
fn the_cli_calibrates_and_its_factors_run_a_scene_and_an_experiment() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("factors.json");
    let log = dir.path().join("log.jsonl");
    let run = |args: &[&str]| {
        let o = common::permap_with_env(args, &[]);
        assert!(o.status.success(), "permap {args:?}: {}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    // A log from the experiment, then a fit of it.
    let exp = dir.path().join("exp");
    let args = ["experiment", "--task", "metric", "--envs", "2", "--steps", "8", "--methods", "Complete", "--no-plots"];
    run(&[&args[..], &["--backend", "cpu", "--out", s(&exp), "--log", s(&log)]].concat());
    let text = run(&["calibrate", "--task", "metric", "--log", s(&log), "--out", s(&out)]);
    assert!(text.contains("light.delta") && text.contains("held-out average NIS"), "{text}");
    let fitted: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(fitted["task"], "metric");
    for key in ["log_likelihood", "parameters", "held_out", "psi_power", "evaluator"] {
        assert!(!fitted["fit"][key].is_null(), "{key}");
    }
    // The block pasted into a scene is accepted by permap eval.
    let scene = serde_json::json!({
        "dims": 2, "targets": [{ "position": [5, 5], "radius": 0.25 }],
        "occluders": [{ "position": [3, 5], "radius": 0.4 }], "factors": fitted["factors"],
    });
    let scene_path = dir.path().join("scene.json");
    std::fs::write(&scene_path, scene.to_string()).unwrap();
    let cands = dir.path().join("c.csv");
    std::fs::write(&cands, "x,y,heading\n1,5,0\n").unwrap();
    let csv_out = dir.path().join("psi.csv");
    run(&["eval", "--scene", s(&scene_path), "--candidates", s(&cands), "--backend", "cpu", "--out", s(&csv_out)]);
    assert!(std::fs::read_to_string(&csv_out).unwrap().lines().count() == 2);
    // The experiment's Calibrated method runs with the file.
    let exp2 = dir.path().join("exp2");
    let args =
        ["experiment", "--task", "metric", "--envs", "1", "--steps", "3", "--methods", "Complete,Calibrated", "--no-plots"];
    run(&[&args[..], &["--backend", "cpu", "--factors", s(&out), "--out", s(&exp2)]].concat());
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(exp2.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["config"]["calibration"]["metric"], fitted["factors"]);
    // A bad log fails with one line naming it, and writes nothing.
    std::fs::write(&log, "{\"kind\":\"header\"}\n").unwrap();
    let bad = dir.path().join("bad.json");
    let o = common::permap_with_env(&["calibrate", "--task", "metric", "--log", s(&log), "--out", s(&bad)], &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("log.jsonl") && err.contains("line 1"), "{err}");
    assert!(!bad.exists());
}

#[test]
fn the_fits_reduced_geometry_gives_the_models_psi() {
    // The fit evaluates ln Ψ(θ) from each measurement's reduced geometry: at any θ it must equal
    // the f64 model's in that measurement's scene.
    let log = permap::sim::training_log(&small(10), Task::Metric, 2, 3).unwrap();
    let data = reduce(&log, Task::Metric, permap::calibrate::Objective::MetricErrors, Default::default()).unwrap();
    assert_eq!(data.len(), log.measurements.len());
    for theta in [paper_theta(), [7.0, 0.5, 1.2, 4.0, 0.6]] {
        for (r, m) in data.iter().zip(&log.measurements) {
            let mut scene = (*m.scene).clone();
            scene.factors = factors_with(&scene.factors, &theta, 1);
            let want = permap::model::factors::log_psi(&scene, m.target, &m.view.position);
            assert!((r.log_psi(&theta) - want).abs() < 1e-12, "{} vs {want}", r.log_psi(&theta));
        }
    }
}

#[test]
fn the_fits_psi_through_the_evaluator_matches_the_reduced_geometry() {
    // The fit's ln Ψ^p of every measurement through the fast CPU path (and the GPU where the
    // tests have one), at the start and at the optimum, equals the reduced geometry's to MODEL.md's
    // tolerance; a different θ does not.
    let log = model_log(5, &[4.0, 3.0, 2.0, 2.0, 0.3], 2);
    let options = FitOptions { intervals: false, powers: [false, true], ..Default::default() };
    let f = fit_log(&log, Task::Metric, &options).unwrap();
    let mut evs = vec![Evaluator::new(BackendChoice::Cpu).unwrap()];
    if let Some(g) = common::gpu::gpu_evaluator_with("the fit through the GPU", common::gpu::test_options()) {
        evs.push(g);
    }
    for mut ev in evs {
        let c = permap::calibrate::check_with_evaluator(&log, &f, &mut ev).unwrap();
        assert_eq!(c.measurements, log.measurements.len());
        assert!(c.scenes > 1 && c.scenes < c.measurements, "{} scenes", c.scenes);
        for a in [&c.at_start, &c.at_fit] {
            assert_eq!(a.beyond_tolerance, 0, "{}: {a:?}", c.path);
            assert!((a.log_likelihood.0 - a.log_likelihood.1).abs() < 1e-3 * a.log_likelihood.0.abs().max(1.0), "{a:?}");
        }
        assert!(c.seconds_reduced > 0.0 && c.seconds_evaluator > 0.0);
        let data = reduce(&log, Task::Metric, f.objective, Default::default()).unwrap();
        let other = evaluator_log_psi(&log, &data, &[1.0, 1.0, 1.0, 1.0, 1.0], 2, &mut ev).unwrap();
        let theta = theta_of(&f.factors);
        let differ = data.iter().zip(&other).filter(|(r, o)| (2.0 * r.log_psi(&theta) - **o).abs() > 1e-3).count();
        assert!(differ > data.len() / 10, "another θ gives another ln Ψ on only {differ} measurements");
    }
    let json = f.to_json();
    assert!(json["fit"].get("evaluator").is_none(), "no check, no key");
}

#[test]
fn the_width_scan_finds_the_best_width_on_a_fine_grid() {
    use permap::testkit::calibrate::{LIGHT_WIDTH, best_light_width, exact_width, log_likelihood};
    // At several θ and both powers, no width of a fine grid (nor the bounds) beats the scan's,
    // and the scan's maximum is the likelihood at the width it returns.
    let config = ExperimentConfig { steps: 20, plots: false, backend: BackendChoice::Cpu, ..ExperimentConfig::default() };
    let log = permap::sim::training_log(&config, Task::Metric, 2, 5).unwrap();
    let data = reduce(&log, Task::Metric, permap::calibrate::Objective::MetricErrors, Default::default()).unwrap();
    assert!(exact_width(&data));
    let (lo, hi) = BOUNDS[LIGHT_WIDTH];
    for (theta, p) in [(paper_theta(), 1), ([6.0, 4.0, 2.0, 2.0, 0.3], 2), ([1.0, 9.0, 0.5, 0.0, 1.0], 1)] {
        let (w, l) = best_light_width(&data, &theta, p);
        assert!((lo..=hi).contains(&w));
        let mut t = theta;
        t[LIGHT_WIDTH] = w;
        assert!((log_likelihood(&data, &t, p) - l).abs() < 1e-9);
        for k in 0..=2000 {
            t[LIGHT_WIDTH] = lo + (hi - lo) * (k as f64 / 2000.0).powi(2);
            let other = log_likelihood(&data, &t, p);
            assert!(other <= l + 1e-9, "θ {theta:?}: w = {} gives {other} > {l} at the scan's w = {w}", t[LIGHT_WIDTH]);
        }
    }
}
