//! The candidate reader on arbitrary bytes, in 2D and 3D: candidates or an error, never a panic;
//! every candidate it accepts is finite.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    for dims in [2, 3] {
        if let Ok(cands) = permap::scene::candidates::parse(text, dims, "<fuzz>") {
            assert!(cands.iter().all(|c| c.position.iter().all(|x| x.is_finite()) && c.yaw.is_finite() && c.pitch.is_finite()));
        }
    }
});
