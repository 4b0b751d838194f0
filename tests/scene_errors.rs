//! Every bad-input case of SCENE.md, through the library and through the binary: one error line
//! that names the file and the JSON path (or the CSV row and column), and no output created.

mod common;

use std::path::{Path, PathBuf};

use common::s;

use permap::Scene;

/// A valid 2D scene; each case replaces one piece of it.
const GOOD: &str = r#"{
  "dims": 2,
  "bounds": { "min": [0.0, 0.0], "max": [10.0, 10.0] },
  "targets": [
    { "position": [2.0, 3.0], "radius": 0.2,
      "covariance": [[1.0, 0.0], [0.0, 1.0]],
      "class_probs": [0.34, 0.33, 0.33] }
  ],
  "occluders": [ { "position": [4.0, 4.0], "radius": 0.4 } ],
  "lights": [ { "position": [9.0, 1.0] }, { "direction": [0.0, -1.0] } ],
  "previous_poses": [ { "position": [1.0, 1.0], "heading": 0.5 } ],
  "factors": {
    "occlusion":  { "enabled": true, "delta": 3.0, "width": null },
    "light":      { "enabled": true, "delta": 2.0, "width": 3.0 },
    "redundancy": { "enabled": true, "delta": 3.0, "sigma": 0.1 },
    "profile": "paper"
  },
  "sensor": { "range": 5.0, "fov_deg": 69.0, "vfov_deg": 42.0,
              "sigma_range": 0.3, "sigma_bearing": 0.1 }
}"#;

/// A bad scene: the text replaced in [`GOOD`], the JSON path the error must name, and a fragment of
/// the message that says what is wrong.
struct Case {
    base: &'static str,
    name: &'static str,
    from: &'static str,
    to: &'static str,
    path: &'static str,
    says: &'static str,
}

const fn case(name: &'static str, from: &'static str, to: &'static str, path: &'static str, says: &'static str) -> Case {
    Case { base: GOOD, name, from, to, path, says }
}

/// A valid 3D scene for the cases that only a 3D scene has.
const GOOD_3D: &str = r#"{
  "dims": 3,
  "targets": [ { "position": [1.0, 2.0, 0.5], "radius": 0.2,
                 "covariance": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.5]] } ],
  "occluders": [ { "position": [2.0, 2.0, 0.5], "radius": 0.3 } ],
  "lights": [ { "direction": [0.0, 0.0, -1.0] } ],
  "previous_poses": [ { "position": [0.0, 0.0, 1.0], "yaw": 0.3, "pitch": -0.1 } ]
}"#;

const fn case_3d(name: &'static str, from: &'static str, to: &'static str, path: &'static str, says: &'static str) -> Case {
    Case { base: GOOD_3D, name, from, to, path, says }
}

const TARGET_POS: &str = r#""position": [2.0, 3.0]"#;
const COV: &str = r#""covariance": [[1.0, 0.0], [0.0, 1.0]]"#;
const PROBS: &str = r#""class_probs": [0.34, 0.33, 0.33]"#;
const LIGHTS: &str = r#""lights": [ { "position": [9.0, 1.0] }, { "direction": [0.0, -1.0] } ]"#;

fn cases() -> Vec<Case> {
    vec![
        case("nan token", TARGET_POS, r#""position": [NaN, 3.0]"#, "targets[0].position", "expected value"),
        case("huge number", TARGET_POS, r#""position": [1e999, 3.0]"#, "targets[0].position", "out of range"),
        case("infinite radius", r#""radius": 0.2"#, r#""radius": -1e999"#, "targets[0].radius", "out of range"),
        case("three components in 2D", TARGET_POS, r#""position": [2.0, 3.0, 1.0]"#, "targets[0].position", "3 components"),
        case("one component", r#""position": [4.0, 4.0]"#, r#""position": [4.0]"#, "occluders[0].position", "1 components"),
        case("bounds component count", r#""max": [10.0, 10.0]"#, r#""max": [10.0]"#, "bounds.max", "components"),
        case(
            "light component count",
            r#""position": [9.0, 1.0]"#,
            r#""position": [9.0, 1.0, 2.0]"#,
            "lights[0].position",
            "components",
        ),
        case(
            "pose component count",
            r#""position": [1.0, 1.0]"#,
            r#""position": [1.0]"#,
            "previous_poses[0].position",
            "components",
        ),
        case("negative target radius", r#""radius": 0.2"#, r#""radius": -0.2"#, "targets[0].radius", "negative"),
        case("negative occluder radius", r#""radius": 0.4"#, r#""radius": -0.4"#, "occluders[0].radius", "negative"),
        case(
            "negative light width",
            r#""delta": 2.0, "width": 3.0"#,
            r#""delta": 2.0, "width": -3.0"#,
            "factors.light.width",
            "> 0",
        ),
        case("negative occlusion width", r#""width": null"#, r#""width": -1.0"#, "factors.occlusion.width", "> 0"),
        case("negative redundancy sigma", r#""sigma": 0.1"#, r#""sigma": -0.1"#, "factors.redundancy.sigma", "> 0"),
        case("negative sensor sigma", r#""sigma_range": 0.3"#, r#""sigma_range": -0.3"#, "sensor.sigma_range", "> 0"),
        case("zero bearing sigma", r#""sigma_bearing": 0.1"#, r#""sigma_bearing": 0.0"#, "sensor.sigma_bearing", "> 0"),
        case("negative minimum range", r#""range": 5.0,"#, r#""range": 5.0, "min_range": -0.5,"#, "sensor.min_range", "negative"),
        case(
            "infinite minimum range",
            r#""range": 5.0,"#,
            r#""range": 5.0, "min_range": 1e999,"#,
            "sensor.min_range",
            "out of range",
        ),
        case(
            "minimum range above the range",
            r#""range": 5.0,"#,
            r#""range": 5.0, "min_range": 6.0,"#,
            "sensor.min_range",
            "above sensor.range 5 m",
        ),
        case(
            "default minimum range above a short range",
            r#""range": 5.0,"#,
            r#""range": 0.5,"#,
            "sensor.min_range",
            "(the default)",
        ),
        case(
            "negative delta",
            r#""delta": 3.0, "width": null"#,
            r#""delta": -3.0, "width": null"#,
            "factors.occlusion.delta",
            "negative",
        ),
        case(
            "zero-length direction",
            r#""direction": [0.0, -1.0]"#,
            r#""direction": [0.0, 0.0]"#,
            "lights[1].direction",
            "zero-length",
        ),
        case(
            "covariance not positive definite",
            COV,
            r#""covariance": [[1.0, 0.0], [0.0, -1.0]]"#,
            "targets[0].covariance",
            "positive definite",
        ),
        case(
            "covariance singular",
            COV,
            r#""covariance": [[1.0, 1.0], [1.0, 1.0]]"#,
            "targets[0].covariance",
            "positive definite",
        ),
        case(
            "covariance asymmetric",
            COV,
            r#""covariance": [[1.0, 0.5], [0.2, 1.0]]"#,
            "targets[0].covariance[1][0]",
            "symmetric",
        ),
        case("covariance row count", COV, r#""covariance": [[1.0, 0.0]]"#, "targets[0].covariance", "1 rows"),
        case("covariance row length", COV, r#""covariance": [[1.0, 0.0], [0.0]]"#, "targets[0].covariance[1]", "1 entries"),
        case("negative class probability", PROBS, r#""class_probs": [1.2, -0.2, 0.0]"#, "targets[0].class_probs[1]", "negative"),
        case(
            "class probabilities not summing to 1",
            PROBS,
            r#""class_probs": [0.5, 0.4, 0.05]"#,
            "targets[0].class_probs",
            "sums to",
        ),
        case(
            "target at an occluder",
            r#""position": [4.0, 4.0]"#,
            r#""position": [2.0, 3.0]"#,
            "occluders[0].position",
            "coincides with targets[0].position",
        ),
        case(
            "target at a point light",
            r#""position": [9.0, 1.0]"#,
            r#""position": [2.0, 3.0]"#,
            "lights[0].position",
            "coincides with targets[0].position",
        ),
        case("unknown field raduis", r#""radius": 0.2"#, r#""raduis": 0.2"#, "targets[0]", "raduis"),
        case("unknown top-level field", r#""dims": 2,"#, r#""dims": 2, "targetz": [],"#, "targetz", "unknown field"),
        case("unknown sensor field", r#""range": 5.0"#, r#""rnage": 5.0"#, "sensor", "rnage"),
        case(
            "light with both position and direction",
            LIGHTS,
            r#""lights": [ { "position": [9.0, 1.0], "direction": [0.0, -1.0] } ]"#,
            "lights[0]",
            "exactly one",
        ),
        case("light with neither position nor direction", LIGHTS, r#""lights": [ { } ]"#, "lights[0]", "exactly one"),
        case("dims 4", r#""dims": 2"#, r#""dims": 4"#, "dims", "expected 2 or 3"),
        case("a 2D pose with yaw", r#""heading": 0.5"#, r#""yaw": 0.5"#, "previous_poses[0]", "heading"),
        case("a string for a number", r#""radius": 0.4"#, r#""radius": "big""#, "occluders[0].radius", "invalid type"),
        case("trailing comma", r#""profile": "paper""#, r#""profile": "paper", "#, "factors", "trailing comma"),
        case_3d(
            "2 components in 3D",
            r#""position": [2.0, 2.0, 0.5]"#,
            r#""position": [2.0, 2.0]"#,
            "occluders[0].position",
            "a 3D scene expects 3",
        ),
        case_3d("a 3D pose with heading", r#""yaw": 0.3, "pitch": -0.1"#, r#""heading": 0.3"#, "previous_poses[0]", "yaw"),
        case_3d(
            "a 2x2 covariance in 3D",
            r#""covariance": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.5]]"#,
            r#""covariance": [[1.0, 0.0], [0.0, 1.0]]"#,
            "targets[0].covariance",
            "3x3",
        ),
        case_3d(
            "a 3D covariance not positive definite",
            "[0.0, 0.0, 0.5]]",
            "[0.0, 0.0, -0.5]]",
            "targets[0].covariance",
            "positive definite",
        ),
        case_3d(
            "a zero 3D direction",
            r#""direction": [0.0, 0.0, -1.0]"#,
            r#""direction": [0.0, 0.0, 0.0]"#,
            "lights[0].direction",
            "zero-length",
        ),
        case("empty bounds", r#""max": [10.0, 10.0]"#, r#""max": [10.0, 0.0]"#, "bounds.max[1]", "positive size"),
        case(
            "a detector below chance",
            r#""sigma_bearing": 0.1 }"#,
            r#""sigma_bearing": 0.1, "confidence_far": 0.3 }"#,
            "sensor.confidence_far",
            "below chance",
        ),
        case_3d(
            "a zero occlusion width",
            r#""radius": 0.2,
                 "covariance": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.5]] } ],
  "occluders": [ { "position": [2.0, 2.0, 0.5], "radius": 0.3 } ]"#,
            r#""covariance": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.5]] } ],
  "occluders": [ { "position": [2.0, 2.0, 0.5] } ]"#,
            "occluders[0].radius",
            "occlusion width",
        ),
    ]
}

fn bad_text(c: &Case) -> String {
    assert!(c.base.contains(c.from), "case {:?}: {:?} is not in the good scene", c.name, c.from);
    c.base.replacen(c.from, c.to, 1)
}

#[test]
fn the_good_scene_loads() {
    let scene = Scene::from_json_str(GOOD, "good.json").expect("the base scene is valid");
    assert_eq!(scene.targets.len(), 1);
    assert_eq!(scene.lights.len(), 2);
    let scene = Scene::from_json_str(GOOD_3D, "good3d.json").expect("the 3D base scene is valid");
    assert_eq!(scene.dims, 3);
}

#[test]
fn every_bad_scene_names_its_field_through_the_library() {
    let mut failures = Vec::new();
    for c in cases() {
        match Scene::from_json_str(&bad_text(&c), "bad.json") {
            Ok(_) => failures.push(format!("{}: accepted", c.name)),
            Err(e) => {
                let msg = e.to_string();
                let expected_prefix = format!("bad.json: {}", c.path);
                if !msg.starts_with(&expected_prefix) || !msg.contains(c.says) {
                    failures.push(format!(
                        "{}: got {msg:?}, expected it to start with {expected_prefix:?} and say {:?}",
                        c.name, c.says
                    ));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{} bad scenes were not reported as expected:\n{}", failures.len(), failures.join("\n"));
}

/// Runs the binary; returns (success, stderr).
fn permap(args: &[&str]) -> (bool, String) {
    let out = common::permap_with_env(args, &[]);
    (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned())
}

/// Checks a failed run: non-zero, one line on stderr naming `names`, and `forbidden` not created.
fn assert_clean_failure(what: &str, ok: bool, stderr: &str, names: &[&str], forbidden: &Path) {
    assert!(!ok, "{what}: the command succeeded on a bad input");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{what}: expected one error line, got {stderr:?}");
    for n in names {
        assert!(lines[0].contains(n), "{what}: the error {:?} does not name {n:?}", lines[0]);
    }
    assert!(!forbidden.exists(), "{what}: {} was created for a bad input", forbidden.display());
}

#[test]
fn every_bad_scene_fails_cleanly_through_the_binary() {
    let dir = tempfile::tempdir().unwrap();
    for (i, c) in cases().iter().enumerate() {
        let scene = dir.path().join(format!("bad-{i}.json"));
        std::fs::write(&scene, bad_text(c)).unwrap();
        let out_dir = dir.path().join(format!("out-{i}"));
        let png = out_dir.join("map.png");
        let (ok, err) = permap(&["map", "--scene", s(&scene), "--out", s(&png), "--backend", "cpu", "--resolution", "16"]);
        assert_clean_failure(&format!("map, {}", c.name), ok, &err, &[&format!("bad-{i}.json"), c.path], &out_dir);
        let csv = out_dir.join("psi.csv");
        let cands = dir.path().join("c.csv");
        std::fs::write(&cands, "x,y,heading\n1,1,0\n").unwrap();
        let (ok, err) = permap(&["eval", "--scene", s(&scene), "--candidates", s(&cands), "--out", s(&csv), "--backend", "cpu"]);
        assert_clean_failure(&format!("eval, {}", c.name), ok, &err, &[&format!("bad-{i}.json"), c.path], &out_dir);
    }
}

#[test]
fn a_truncated_scene_names_the_file_and_the_end() {
    let msg = Scene::from_json_str(&GOOD[..GOOD.len() / 2], "cut.json").unwrap_err().to_string();
    assert!(msg.starts_with("cut.json: ") && msg.contains("EOF"), "{msg}");
}

#[test]
fn a_missing_scene_file_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nowhere.json");
    let out = dir.path().join("o").join("map.png");
    let (ok, err) = permap(&["map", "--scene", s(&missing), "--out", s(&out), "--backend", "cpu"]);
    assert_clean_failure("missing scene", ok, &err, &["nowhere.json"], &dir.path().join("o"));
}

/// A bad candidate file: its text, the row and column the error must name.
struct CsvCase {
    name: &'static str,
    text: &'static str,
    names: &'static [&'static str],
}

fn csv_cases() -> Vec<CsvCase> {
    vec![
        CsvCase { name: "extra column in the header", text: "x,y,heading,speed\n1,1,0,2\n", names: &["row 0", "header"] },
        CsvCase { name: "extra cell in a row", text: "x,y,heading\n1,1,0\n2,2,0,5\n", names: &["row 2", "column 4 (extra)"] },
        CsvCase { name: "missing cell", text: "x,y,heading\n1,1\n", names: &["row 1", "column heading", "missing"] },
        CsvCase { name: "non-numeric cell", text: "x,y,heading\n1,1,0\n1,abc,0\n", names: &["row 2", "column y", "abc"] },
        CsvCase { name: "NaN cell", text: "x,y,heading\n1,1,NaN\n", names: &["row 1", "column heading", "finite"] },
        CsvCase { name: "infinite cell", text: "x,y,heading\ninf,1,0\n", names: &["row 1", "column x", "finite"] },
        CsvCase { name: "huge cell", text: "x,y,heading\n1e999,1,0\n", names: &["row 1", "column x", "finite"] },
        CsvCase { name: "wrong header", text: "x,y,theta\n1,1,0\n", names: &["row 0", "header", "x,y,heading"] },
        CsvCase { name: "3D header for a 2D scene", text: "x,y,z,yaw,pitch\n1,1,1,0,0\n", names: &["header", "x,y,heading"] },
        CsvCase { name: "no header", text: "1,1,0\n", names: &["header"] },
    ]
}

#[test]
fn every_bad_candidate_file_names_row_and_column_through_the_library() {
    for c in csv_cases() {
        let err =
            permap::scene::candidates::parse(c.text, 2, "cands.csv").err().unwrap_or_else(|| panic!("{}: accepted", c.name));
        let msg = err.to_string();
        assert!(msg.starts_with("cands.csv: "), "{}: {msg}", c.name);
        for n in c.names {
            assert!(msg.contains(n), "{}: {msg:?} does not say {n:?}", c.name);
        }
    }
}

#[test]
fn every_bad_candidate_file_fails_cleanly_through_the_binary() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("good.json");
    std::fs::write(&scene, GOOD).unwrap();
    for (i, c) in csv_cases().iter().enumerate() {
        let cands = dir.path().join(format!("cands-{i}.csv"));
        std::fs::write(&cands, c.text).unwrap();
        let out_dir = dir.path().join(format!("out-{i}"));
        let csv = out_dir.join("psi.csv");
        let (ok, err) = permap(&["eval", "--scene", s(&scene), "--candidates", s(&cands), "--out", s(&csv), "--backend", "cpu"]);
        let mut names = vec![format!("cands-{i}.csv")];
        names.extend(c.names.iter().map(|n| n.to_string()));
        let names: Vec<&str> = names.iter().map(String::as_str).collect();
        assert_clean_failure(&format!("eval, {}", c.name), ok, &err, &names, &out_dir);
        let best = out_dir.join("best.json");
        let (ok, err) = permap(&[
            "plan",
            "--scene",
            s(&scene),
            "--pose",
            "5,5,0",
            "--candidates",
            s(&cands),
            "--out",
            s(&best),
            "--backend",
            "cpu",
        ]);
        assert_clean_failure(&format!("plan, {}", c.name), ok, &err, &names, &out_dir);
    }
}

#[test]
fn a_failing_run_leaves_an_existing_output_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("good.json");
    std::fs::write(&scene, GOOD).unwrap();
    let cands = dir.path().join("bad.csv");
    std::fs::write(&cands, "x,y,heading\n1,oops,0\n").unwrap();
    let out = dir.path().join("psi.csv");
    std::fs::write(&out, "previous\n").unwrap();
    let (ok, _) = permap(&["eval", "--scene", s(&scene), "--candidates", s(&cands), "--out", s(&out), "--backend", "cpu"]);
    assert!(!ok);
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "previous\n");
    let leftovers: Vec<PathBuf> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(leftovers.len(), 3, "{leftovers:?}");
}

/// `sensor.min_range` of a scene built in code goes through the same checks as one read from JSON:
/// not finite, negative and above the range are errors naming the field; 0 and the range itself are
/// allowed, and the value is written back by `to_json`.
#[test]
fn a_minimum_range_built_in_code_is_checked_and_round_trips() {
    let good = Scene::from_json_str(GOOD, "good.json").unwrap();
    assert_eq!(good.sensor.min_range, 1.0, "the default");
    for (value, says) in
        [(f64::NAN, "not a finite number"), (f64::INFINITY, "not a finite number"), (-1e-9, "negative"), (5.001, "above")]
    {
        let mut scene = good.clone();
        scene.sensor.min_range = value;
        let e = scene.validate("code").expect_err(&format!("min_range {value} accepted")).to_string();
        assert!(e.starts_with("code: sensor.min_range") && e.contains(says) && !e.contains('\n'), "{value}: {e}");
    }
    for value in [0.0, 2.5, 5.0] {
        let mut scene = good.clone();
        scene.sensor.min_range = value;
        scene.validate("code").unwrap();
        let back = Scene::from_json_str(&scene.to_json(), "back.json").unwrap();
        assert_eq!(back.sensor.min_range, value);
    }
}
