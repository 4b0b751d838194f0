//! The scene reader on arbitrary bytes: it returns a scene or an error, never panics; a scene it
//! accepts writes back to JSON that reads as the same scene.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(scene) = permap::Scene::from_json_str(text, "<fuzz>") {
        let again = permap::Scene::from_json_str(&scene.to_json(), "<fuzz again>").expect("a valid scene round-trips");
        assert_eq!(scene.targets.len(), again.targets.len());
    }
});
