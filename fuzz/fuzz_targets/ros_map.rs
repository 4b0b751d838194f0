//! The map_server reader on arbitrary bytes: the YAML before the first NUL byte, the image after
//! it. The YAML gives its keys or an error; the image, read in every mode (with the YAML's keys
//! when they parse), gives a map of width x height cells or an error; never a panic.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use permap::scene::map_files::ros::{self, MapMode, RosMapYaml};

fuzz_target!(|data: &[u8]| {
    let (yaml, image) = match data.iter().position(|&b| b == 0) {
        Some(i) => (&data[..i], &data[i + 1..]),
        None => (data, &[][..]),
    };
    let file = Path::new("/fuzz/map.yaml");
    let mut metas = Vec::new();
    if let Ok(text) = std::str::from_utf8(yaml)
        && let Ok(meta) = ros::parse_yaml(text, file)
    {
        assert!(meta.resolution.is_finite() && meta.resolution > 0.0);
        assert!(0.0 <= meta.free_thresh && meta.free_thresh < meta.occupied_thresh && meta.occupied_thresh <= 1.0);
        assert_eq!(meta.origin[2], 0.0);
        metas.push(meta);
    }
    for (mode, negate) in [(MapMode::Trinary, false), (MapMode::Scale, true), (MapMode::Raw, false)] {
        metas.push(RosMapYaml {
            image: "/fuzz/map.pgm".into(),
            resolution: 0.05,
            origin: [-1.0, 2.0, 0.0],
            negate,
            occupied_thresh: 0.65,
            free_thresh: 0.196,
            mode,
        });
    }
    for meta in &metas {
        if let Ok(map) = ros::decode_image(meta, image, &meta.image) {
            assert_eq!(map.cells.len(), map.size[0] * map.size[1]);
            assert_eq!((map.dims, map.size[2], map.resolution), (2, 1, meta.resolution));
        }
    }
});
