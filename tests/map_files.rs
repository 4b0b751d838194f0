//! The map readers (MAPS.md) against hand-made files: ROS map_server YAML + PGM/PNG in every mode,
//! `.npy` voxel grids and PLY point clouds, with the exact cell of every pixel or voxel, the
//! geometry, and one error naming the file and the key for each bad case.

use std::path::{Path, PathBuf};

use permap::PermapError;
use permap::scene::map_files::{self, ros, voxels};
use permap::scene::{Bounds, Cell, MapSource, OccupancyMap, Vec3};

use Cell::{Free as F, Occupied as O, Unknown as U};

// ---------------------------------------------------------------------------------------------
// Writers of test files.

/// A binary PGM (P5) of `w` columns, rows top first.
fn pgm_p5(w: usize, rows: &[&[u8]]) -> Vec<u8> {
    let mut out = format!("P5\n{w} {}\n255\n", rows.len()).into_bytes();
    for r in rows {
        assert_eq!(r.len(), w);
        out.extend_from_slice(r);
    }
    out
}

/// A PNG of the given colour type from raw interleaved samples.
fn png(w: u32, h: u32, color: image::ExtendedColorType, data: &[u8]) -> Vec<u8> {
    use image::ImageEncoder;
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out).write_image(data, w, h, color).unwrap();
    out
}

const STANDARD: &str = "resolution: 0.5\norigin: [-1.0, 2.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n";

/// Writes `yaml` (with `image: <image_name>` first) and the image into `dir`; returns the YAML's path.
fn ros_files(dir: &Path, image_name: &str, image: &[u8], yaml: &str) -> PathBuf {
    let img = dir.join(image_name);
    if let Some(parent) = img.parent() {
        std::fs::create_dir_all(parent).unwrap();
    }
    std::fs::write(&img, image).unwrap();
    let y = dir.join("map.yaml");
    std::fs::write(&y, format!("image: {image_name}\n{yaml}")).unwrap();
    y
}

/// The cells of a 2D map as rows, top row first (as an image is written).
fn rows_top_first(m: &OccupancyMap) -> Vec<Vec<Cell>> {
    (0..m.size[1]).rev().map(|j| (0..m.size[0]).map(|i| m.cell(i, j, 0)).collect()).collect()
}

/// Checks that `r` is a map error naming `file` and `key` whose message says `says`.
#[track_caller]
fn assert_map_error<T: std::fmt::Debug>(r: permap::Result<T>, file: &Path, key: &str, says: &str) {
    match r {
        Err(PermapError::Map { file: f, key: k, message }) => {
            assert_eq!(f, file, "the error names the wrong file: {message}");
            assert_eq!(k, key, "the error names the wrong key: {message}");
            assert!(message.contains(says), "the message {message:?} does not say {says:?}");
        }
        other => panic!("expected a map error at {}: {key}, got {other:?}", file.display()),
    }
}

// ---------------------------------------------------------------------------------------------
// ROS map_server maps.

#[test]
fn trinary_pgm_reads_every_pixel_with_the_rows_flipped() {
    let dir = tempfile::tempdir().unwrap();
    // 205 is map_saver's unknown grey: p = 1 - 205/255 = 0.196.. is not below free_thresh 0.196.
    let image = pgm_p5(3, &[&[0, 254, 205], &[255, 100, 89]]);
    let yaml = ros_files(dir.path(), "m.pgm", &image, STANDARD);
    let m = map_files::load_occupancy(&yaml).unwrap();
    assert_eq!((m.dims, m.size), (2, [3, 2, 1]));
    assert_eq!((m.origin, m.resolution), (Vec3::new(-1.0, 2.0, 0.0), 0.5));
    // 100: p = 0.608, unknown; 89: p = 0.651, occupied.
    assert_eq!(rows_top_first(&m), vec![vec![O, F, U], vec![F, U, O]]);
    // Image row 1 (the bottom row) is j = 0 and covers y in [2.0, 2.5).
    assert_eq!(m.cell(0, 0, 0), F);
    assert_eq!(m.cell(0, 1, 0), O);
    assert_eq!(m.cell_of(&Vec3::new(-0.9, 2.7, 0.0)), Some([0, 1, 0]));
    assert_eq!(m.cell_of(&Vec3::new(0.4, 2.1, 0.0)), Some([2, 0, 0]));
    let e = m.extent();
    assert_eq!((e.min, e.max), (Vec3::new(-1.0, 2.0, 0.0), Vec3::new(0.5, 3.0, 0.0)));
    assert_eq!(m.source, MapSource::Occupancy { yaml: yaml.clone() });
}

#[test]
fn negate_swaps_black_and_white_as_an_integer_or_a_boolean() {
    let dir = tempfile::tempdir().unwrap();
    let image = pgm_p5(3, &[&[0, 254, 205]]);
    for negate in ["1", "true", "yes"] {
        let yaml = ros_files(dir.path(), "m.pgm", &image, &STANDARD.replace("negate: 0", &format!("negate: {negate}")));
        let m = map_files::load_occupancy(&yaml).unwrap();
        // negated: p = shade; 205/255 = 0.80 is occupied.
        assert_eq!(rows_top_first(&m), vec![vec![F, O, O]], "negate: {negate}");
    }
    for negate in ["0", "false"] {
        let yaml = ros_files(dir.path(), "m.pgm", &image, &STANDARD.replace("negate: 0", &format!("negate: {negate}")));
        assert_eq!(rows_top_first(&map_files::load_occupancy(&yaml).unwrap()), vec![vec![O, F, U]], "negate: {negate}");
    }
}

#[test]
fn ascii_pgm_with_comments_in_its_header_reads_like_the_binary_one() {
    let dir = tempfile::tempdir().unwrap();
    let p2 = "P2\n# CREATOR: GIMP PNM Filter Version 1.1\n3 2\n# a comment between the size and the maxval\n255\n0 254 205\n255 100 89\n";
    let yaml = ros_files(dir.path(), "m.pgm", p2.as_bytes(), STANDARD);
    let ascii = map_files::load_occupancy(&yaml).unwrap();
    assert_eq!(rows_top_first(&ascii), vec![vec![O, F, U], vec![F, U, O]]);
    let p5 = b"P5\n# comment\n3 2\n255\n\x00\xfe\xcd\xff\x64\x59";
    let yaml = ros_files(dir.path(), "m.pgm", p5, STANDARD);
    assert_eq!(map_files::load_occupancy(&yaml).unwrap().cells, ascii.cells);
}

#[test]
fn png_grey_rgb_and_rgba_use_the_mean_of_the_colour_channels() {
    use image::ExtendedColorType::{L8, Rgb8, Rgba8};
    let dir = tempfile::tempdir().unwrap();
    let grey = png(3, 1, L8, &[0, 254, 205]);
    let yaml = ros_files(dir.path(), "g.png", &grey, STANDARD);
    assert_eq!(rows_top_first(&map_files::load_occupancy(&yaml).unwrap()), vec![vec![O, F, U]]);

    // Means 85 (p = 0.667, occupied), 170 (p = 0.333, unknown), 236.7 (p = 0.072, free).
    let rgb = png(3, 1, Rgb8, &[255, 0, 0, 255, 255, 0, 200, 255, 255]);
    let yaml = ros_files(dir.path(), "c.png", &rgb, STANDARD);
    assert_eq!(rows_top_first(&map_files::load_occupancy(&yaml).unwrap()), vec![vec![O, U, F]]);

    // Alpha is not a colour: in trinary mode a transparent pixel is read by its colour.
    let rgba = png(3, 1, Rgba8, &[255, 0, 0, 255, 255, 255, 0, 0, 200, 255, 255, 10]);
    let yaml = ros_files(dir.path(), "a.png", &rgba, STANDARD);
    assert_eq!(rows_top_first(&map_files::load_occupancy(&yaml).unwrap()), vec![vec![O, U, F]]);
}

#[test]
fn scale_mode_makes_every_pixel_that_is_not_opaque_unknown() {
    use image::ExtendedColorType::{La8, Rgba8};
    let dir = tempfile::tempdir().unwrap();
    let scale = format!("{STANDARD}mode: scale\n");
    // Opaque black, transparent black, opaque white, almost opaque white, opaque mid-grey.
    let rgba = png(5, 1, Rgba8, &[0, 0, 0, 255, 0, 0, 0, 0, 255, 255, 255, 255, 255, 255, 255, 254, 128, 128, 128, 255]);
    let yaml = ros_files(dir.path(), "a.png", &rgba, &scale);
    assert_eq!(rows_top_first(&map_files::load_occupancy(&yaml).unwrap()), vec![vec![O, U, F, U, U]]);
    let la = png(2, 1, La8, &[0, 255, 0, 100]);
    let yaml = ros_files(dir.path(), "la.png", &la, &scale);
    assert_eq!(rows_top_first(&map_files::load_occupancy(&yaml).unwrap()), vec![vec![O, U]]);
    // A PGM has no alpha: scale reads like trinary.
    let yaml = ros_files(dir.path(), "m.pgm", &pgm_p5(3, &[&[0, 254, 205]]), &scale);
    assert_eq!(rows_top_first(&map_files::load_occupancy(&yaml).unwrap()), vec![vec![O, F, U]]);
}

#[test]
fn raw_mode_reads_the_pixel_value_as_a_percentage() {
    let dir = tempfile::tempdir().unwrap();
    let raw = format!("{STANDARD}mode: raw\n");
    // Thresholds 65 and 19.6: 0 and 19 free, 20 and 50 and 65 unknown, 66 and 100 occupied,
    // 101 and 255 unknown; negate is not applied in raw mode.
    let values = [0u8, 19, 20, 50, 65, 66, 100, 101, 255];
    let yaml = ros_files(dir.path(), "m.pgm", &pgm_p5(values.len(), &[&values]), &raw);
    let expected = vec![vec![F, F, U, U, U, O, O, U, U]];
    assert_eq!(rows_top_first(&map_files::load_occupancy(&yaml).unwrap()), expected);
    let yaml = ros_files(dir.path(), "m.pgm", &pgm_p5(values.len(), &[&values]), &raw.replace("negate: 0", "negate: 1"));
    assert_eq!(rows_top_first(&map_files::load_occupancy(&yaml).unwrap()), expected);
}

#[test]
fn extra_keys_comments_and_folders_are_handled_as_map_server_does() {
    let dir = tempfile::tempdir().unwrap();
    let yaml_text = "# saved by map_saver\nimage: img/m.pgm\nmode: trinary\nresolution: 0.05 # m per pixel\n\
                     origin: [-10, -10.5, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\nmap_type: occupancy\n\
                     extra: {nested: [1, 2]}\n";
    let maps = dir.path().join("maps");
    std::fs::create_dir_all(maps.join("img")).unwrap();
    std::fs::write(maps.join("img/m.pgm"), pgm_p5(2, &[&[0, 255]])).unwrap();
    std::fs::write(maps.join("map.yaml"), yaml_text).unwrap();
    let m = map_files::load_occupancy(maps.join("map.yaml")).unwrap();
    assert_eq!((m.origin, m.resolution, rows_top_first(&m)), (Vec3::new(-10.0, -10.5, 0.0), 0.05, vec![vec![O, F]]));

    // An absolute image path is used as it is.
    let abs = maps.join("img/m.pgm");
    std::fs::write(dir.path().join("abs.yaml"), format!("image: {}\n{STANDARD}", abs.display())).unwrap();
    assert_eq!(map_files::load_occupancy(dir.path().join("abs.yaml")).unwrap().cells, m.cells);
}

#[test]
fn every_bad_yaml_names_the_file_and_the_key() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("m.pgm"), pgm_p5(1, &[&[0]])).unwrap();
    let full = format!("image: m.pgm\n{STANDARD}");
    let cases: Vec<(&str, String, &str, &str)> = vec![
        ("missing image", full.replace("image: m.pgm\n", ""), "image", "is missing"),
        ("empty image", full.replace("image: m.pgm", "image: ''"), "image", "non-empty string"),
        ("missing resolution", full.replace("resolution: 0.5\n", ""), "resolution", "is missing"),
        ("missing origin", full.replace("origin: [-1.0, 2.0, 0.0]\n", ""), "origin", "is missing"),
        ("missing negate", full.replace("negate: 0\n", ""), "negate", "is missing"),
        ("missing occupied_thresh", full.replace("occupied_thresh: 0.65\n", ""), "occupied_thresh", "is missing"),
        ("missing free_thresh", full.replace("free_thresh: 0.196\n", ""), "free_thresh", "is missing"),
        ("zero resolution", full.replace("resolution: 0.5", "resolution: 0"), "resolution", "finite number > 0"),
        ("negative resolution", full.replace("resolution: 0.5", "resolution: -0.1"), "resolution", "finite number > 0"),
        ("nan resolution", full.replace("resolution: 0.5", "resolution: .nan"), "resolution", "finite number > 0"),
        ("infinite resolution", full.replace("resolution: 0.5", "resolution: .inf"), "resolution", "finite number > 0"),
        ("text resolution", full.replace("resolution: 0.5", "resolution: fine"), "resolution", "expected a number"),
        ("threshold above 1", full.replace("occupied_thresh: 0.65", "occupied_thresh: 1.5"), "occupied_thresh", "outside [0, 1]"),
        ("threshold below 0", full.replace("free_thresh: 0.196", "free_thresh: -0.1"), "free_thresh", "outside [0, 1]"),
        (
            "thresholds crossed",
            full.replace("free_thresh: 0.196", "free_thresh: 0.7"),
            "free_thresh",
            "not below occupied_thresh",
        ),
        ("thresholds equal", full.replace("free_thresh: 0.196", "free_thresh: 0.65"), "free_thresh", "not below occupied_thresh"),
        ("short origin", full.replace("[-1.0, 2.0, 0.0]", "[-1.0, 2.0]"), "origin", "expected 3"),
        ("origin not a list", full.replace("[-1.0, 2.0, 0.0]", "3"), "origin", "expected a list"),
        ("origin not a number", full.replace("[-1.0, 2.0, 0.0]", "[-1.0, x, 0.0]"), "origin[1]", "finite number"),
        ("yaw", full.replace("[-1.0, 2.0, 0.0]", "[-1.0, 2.0, 0.5]"), "origin[2]", "yaw 0.5 is not supported"),
        ("negate 2", full.replace("negate: 0", "negate: 2"), "negate", "expected 0 or 1"),
        ("bad mode", format!("{full}mode: fancy\n"), "mode", "trinary, scale or raw"),
        ("bad YAML", format!("{full}oops: [unclosed\n"), "(file)", "is not valid YAML"),
        ("not a mapping", "- image\n- m.pgm\n".into(), "(file)", "mapping"),
        ("empty file", "".into(), "(file)", "is empty"),
        ("two documents", format!("{full}---\n{full}"), "(file)", "2 YAML documents"),
    ];
    for (name, text, key, says) in cases {
        let yaml = dir.path().join(format!("{}.yaml", name.replace(' ', "_")));
        std::fs::write(&yaml, &text).unwrap();
        let r = std::panic::catch_unwind(|| assert_map_error(map_files::load_occupancy(&yaml), &yaml, key, says));
        assert!(r.is_ok(), "case {name:?} failed (see above)");
    }
    let missing = dir.path().join("nowhere.yaml");
    assert_map_error(map_files::load_occupancy(&missing), &missing, "(file)", "cannot be read");
}

#[test]
fn every_bad_image_names_the_image_file() {
    let dir = tempfile::tempdir().unwrap();
    let img = dir.path().join("m.pgm");
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("truncated", b"P5\n3 2\n255\n\x00\x01\x02".to_vec(), "cannot be decoded"),
        ("a text file", b"this is not an image\n".to_vec(), "is not an image"),
        ("empty", Vec::new(), "is not an image"),
        ("bad header", b"P5\n3 x\n255\n".to_vec(), "is not a readable image"),
        ("truncated PNG", png(4, 4, image::ExtendedColorType::L8, &[7; 16])[..40].to_vec(), "image"),
        ("header beyond the data", b"P5\n1000 1000\n255\n0123456789".to_vec(), "claims 1000 x 1000 pixels"),
        ("too many cells", b"P5\n1000000 1000000\n255\n".to_vec(), "cells; expected a smaller map"),
        ("more than the memory", b"P6\n260000 260000\n255\n".to_vec(), "not enough memory"),
    ];
    for (name, bytes, says) in cases {
        let yaml = ros_files(dir.path(), "m.pgm", &bytes, STANDARD);
        let r = std::panic::catch_unwind(|| assert_map_error(map_files::load_occupancy(&yaml), &img, "image", says));
        assert!(r.is_ok(), "case {name:?} failed (see above)");
    }
    std::fs::remove_file(&img).unwrap();
    let yaml = dir.path().join("map.yaml");
    assert_map_error(map_files::load_occupancy(&yaml), &img, "image", "cannot be read");
    std::fs::create_dir(&img).unwrap();
    assert_map_error(map_files::load_occupancy(&yaml), &img, "image", "is not a regular file");
}

#[test]
fn parse_yaml_and_decode_image_work_on_bytes() {
    let meta = ros::parse_yaml(&format!("image: m.pgm\n{STANDARD}"), Path::new("/maps/x.yaml")).unwrap();
    assert_eq!(meta.image, Path::new("/maps/m.pgm"));
    assert_eq!((meta.mode, meta.negate, meta.origin), (ros::MapMode::Trinary, false, [-1.0, 2.0, 0.0]));
    let m = ros::decode_image(&meta, &pgm_p5(2, &[&[0, 255], &[255, 0]]), &meta.image).unwrap();
    assert_eq!(rows_top_first(&m), vec![vec![O, F], vec![F, O]]);
    assert_eq!(m.source, MapSource::Memory);
}

// ---------------------------------------------------------------------------------------------
// .npy voxel grids.

/// A version 1.0 `.npy` file: `descr`, `fortran`, `shape` (as Python writes it) and the data.
fn npy(descr: &str, fortran: bool, shape: &str, data: &[u8]) -> Vec<u8> {
    let fortran = if fortran { "True" } else { "False" };
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': {fortran}, 'shape': {shape}, }}");
    while !(10 + header.len() + 1).is_multiple_of(64) {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

#[test]
fn npy_bool_and_uint8_grids_read_x_fastest() {
    let dir = tempfile::tempdir().unwrap();
    // Shape (nz, ny, nx) = (2, 3, 4): the value at [k][j][i] is at (k*3 + j)*4 + i.
    let mut bools = vec![0u8; 24];
    for (k, j, i) in [(0, 0, 1), (1, 2, 3), (1, 0, 0)] {
        bools[(k * 3 + j) * 4 + i] = 1;
    }
    let path = dir.path().join("b.npy");
    std::fs::write(&path, npy("|b1", false, "(2, 3, 4)", &bools)).unwrap();
    let origin = Vec3::new(1.0, -2.0, 0.5);
    let m = map_files::load_voxels(&path, origin, 0.25).unwrap();
    assert_eq!((m.dims, m.size, m.origin, m.resolution), (3, [4, 3, 2], origin, 0.25));
    for k in 0..2 {
        for j in 0..3 {
            for i in 0..4 {
                let expected = if [(0, 0, 1), (1, 2, 3), (1, 0, 0)].contains(&(k, j, i)) { O } else { F };
                assert_eq!(m.cell(i, j, k), expected, "voxel ({i}, {j}, {k})");
            }
        }
    }
    // Voxel (3, 2, 1) covers [1.75, 2) x [-1.5, -1.25) x [0.75, 1).
    assert_eq!(m.cell_of(&Vec3::new(1.8, -1.3, 0.9)), Some([3, 2, 1]));
    assert_eq!(m.extent().max, Vec3::new(2.0, -1.25, 1.0));
    assert_eq!(m.source, MapSource::Voxels { npy: path.clone() });

    let u8s: Vec<u8> = vec![0, 255, 7, 1, 254, 0];
    let path = dir.path().join("u.npy");
    std::fs::write(&path, npy("|u1", false, "(1, 2, 3)", &u8s)).unwrap();
    let m = map_files::load_voxels(&path, Vec3::zeros(), 1.0).unwrap();
    assert_eq!(m.size, [3, 2, 1]);
    assert_eq!(m.cells, vec![F, U, O, O, O, F]);
}

#[test]
fn every_bad_npy_names_the_file_and_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let cases: Vec<(&str, Vec<u8>, &str, &str)> = vec![
        ("float32", npy("<f4", false, "(1, 1, 2)", &[0; 8]), "descr", "'<f4' is not a voxel type; expected bool or uint8"),
        ("int16", npy("<i2", false, "(1, 1, 2)", &[0; 4]), "descr", "expected bool or uint8"),
        ("two axes", npy("|u1", false, "(2, 2)", &[0; 4]), "shape", "has 2 axes; expected 3"),
        ("four axes", npy("|u1", false, "(1, 1, 2, 2)", &[0; 4]), "shape", "has 4 axes"),
        ("fortran order", npy("|u1", true, "(1, 2, 2)", &[0; 4]), "fortran_order", "C-order"),
        ("truncated", npy("|u1", false, "(2, 2, 2)", &[0; 5]), "(data)", "truncated"),
        ("too long", npy("|u1", false, "(1, 1, 2)", &[0; 3]), "(data)", "shape is wrong"),
        ("empty", npy("|u1", false, "(0, 2, 2)", &[]), "shape", "no cells"),
        ("bool not 0 or 1", npy("|b1", false, "(1, 1, 2)", &[0, 2]), "(data)", "cannot be read"),
        ("too many cells", npy("|u1", false, "(100000, 100000, 100000)", &[]), "shape", "expected a smaller map"),
        ("more than the memory", npy("|u1", false, "(4000, 4000, 4290)", &[]), "shape", "not enough memory"),
        ("not npy", b"hello".to_vec(), "(header)", "is not a readable .npy header"),
        (
            "header longer than the file",
            b"\x93NUMPY\x02\x00\x00\x00\x00\x80{'descr'".to_vec(),
            "(header)",
            "claims a header of 2147483648 bytes",
        ),
        // npyz's header parser backtracks exponentially in the nesting (found by fuzzing: minutes).
        (
            "nested header",
            npy("|u1", false, "((((((((((((((((((((1,),),),),),),),),),),),),),),),),),),), 1, 2)", &[0; 2]),
            "(header)",
            "nests brackets 21 deep",
        ),
    ];
    for (name, bytes, key, says) in cases {
        let path = dir.path().join(format!("{}.npy", name.replace(' ', "_")));
        std::fs::write(&path, &bytes).unwrap();
        let r =
            std::panic::catch_unwind(|| assert_map_error(map_files::load_voxels(&path, Vec3::zeros(), 0.1), &path, key, says));
        assert!(r.is_ok(), "case {name:?} failed (see above)");
    }
    let missing = dir.path().join("nowhere.npy");
    assert_map_error(map_files::load_voxels(&missing, Vec3::zeros(), 0.1), &missing, "(file)", "cannot be read");
    // The bytes entry point reads the same files.
    let m = voxels::voxels_from_bytes(&npy("|u1", false, "(1, 1, 2)", &[0, 9]), Path::new("x.npy"), Vec3::zeros(), 0.1).unwrap();
    assert_eq!(m.cells, vec![F, O]);
}

// ---------------------------------------------------------------------------------------------
// PLY point clouds.

const CUBE: Bounds = Bounds { min: Vec3::new(0.0, 0.0, 0.0), max: Vec3::new(2.0, 2.0, 2.0) };

/// The points of the PLY tests: three in two voxels, one on the box's max corner (in the last
/// voxel), one outside and one not finite (binary files only: ASCII PLY has no NaN).
const POINTS: [[f64; 3]; 6] =
    [[0.5, 0.5, 0.5], [1.5, 0.2, 1.9], [0.1, 0.1, 0.1], [2.0, 2.0, 2.0], [3.0, 0.0, 0.0], [f64::NAN, 0.0, 0.0]];

/// Checks the voxels of [`POINTS`] (the first `n` of them) in [`CUBE`] at 1 m.
fn check_cube(v: &map_files::VoxelisedPoints, n: usize) {
    assert_eq!((v.points, v.outside), (n as u64, n as u64 - 4));
    let m = &v.map;
    assert_eq!((m.dims, m.size, m.origin, m.resolution), (3, [2, 2, 2], Vec3::zeros(), 1.0));
    let occupied: Vec<[usize; 3]> =
        (0..8).map(|n| [n % 2, (n / 2) % 2, n / 4]).filter(|&[i, j, k]| m.cell(i, j, k) == O).collect();
    assert_eq!(occupied, vec![[0, 0, 0], [1, 0, 1], [1, 1, 1]]);
    assert!(m.cells.iter().all(|&c| c != U));
}

fn ply_ascii(header_before_vertex: &str) -> String {
    let mut s = format!(
        "ply\nformat ascii 1.0\ncomment made by a test\n{header_before_vertex}element vertex {}\nproperty float x\nproperty float y\nproperty double z\nproperty uchar red\n\
         element face 1\nproperty list uchar int vertex_indices\nend_header\n",
        POINTS.len() - 1
    );
    if !header_before_vertex.is_empty() {
        s.push_str("1 2\n3 4\n");
    }
    for p in &POINTS[..POINTS.len() - 1] {
        s.push_str(&format!("{} {} {} 200\n", p[0], p[1], p[2]));
    }
    s.push_str("3 0 1 2\n");
    s
}

fn ply_binary(big_endian: bool, double: bool) -> Vec<u8> {
    let (format, ty) =
        (if big_endian { "binary_big_endian" } else { "binary_little_endian" }, if double { "double" } else { "float" });
    let mut out = format!(
        "ply\nformat {format} 1.0\nelement vertex {}\nproperty {ty} x\nproperty {ty} y\nproperty {ty} z\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n",
        POINTS.len()
    )
    .into_bytes();
    for p in POINTS {
        for x in p {
            match (double, big_endian) {
                (true, true) => out.extend_from_slice(&x.to_be_bytes()),
                (true, false) => out.extend_from_slice(&x.to_le_bytes()),
                (false, true) => out.extend_from_slice(&(x as f32).to_be_bytes()),
                (false, false) => out.extend_from_slice(&(x as f32).to_le_bytes()),
            }
        }
    }
    out
}

#[test]
fn ply_ascii_and_binary_clouds_voxelise_alike() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a.ply");
    std::fs::write(&path, ply_ascii("")).unwrap();
    let v = map_files::load_points(&path, &CUBE, 1.0).unwrap();
    check_cube(&v, 5);
    assert_eq!(v.map.source, MapSource::Points { ply: path.clone() });
    // An element before the vertices is read past.
    std::fs::write(&path, ply_ascii("element camera 2\nproperty int a\nproperty int b\n")).unwrap();
    check_cube(&map_files::load_points(&path, &CUBE, 1.0).unwrap(), 5);
    for (big, double) in [(false, false), (false, true), (true, false), (true, true)] {
        std::fs::write(&path, ply_binary(big, double)).unwrap();
        check_cube(&map_files::load_points(&path, &CUBE, 1.0).unwrap(), 6);
    }
}

#[test]
fn a_box_not_a_whole_number_of_voxels_gets_a_last_partial_voxel() {
    let bounds = Bounds { min: Vec3::new(0.0, 0.0, 0.0), max: Vec3::new(0.3, 1.0, 0.25) };
    let text = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0.29 0.95 0.24\n0 0 0\n";
    let v = map_files::points::points_from_reader(text.as_bytes(), Path::new("p.ply"), &bounds, 0.1).unwrap();
    // 0.3 / 0.1 is 2.9999999999999996 in floating point: three voxels, not four; 0.25 / 0.1: three.
    assert_eq!(v.map.size, [3, 10, 3]);
    assert_eq!((v.map.cell(2, 9, 2), v.map.cell(0, 0, 0), v.map.cell(1, 0, 0)), (O, O, F));
}

#[test]
fn every_bad_ply_names_the_file_and_the_element() {
    let dir = tempfile::tempdir().unwrap();
    let head = |props: &str| format!("ply\nformat ascii 1.0\nelement vertex 1\n{props}end_header\n");
    let xyz = "property float x\nproperty float y\nproperty float z\n";
    let cases: Vec<(&str, Vec<u8>, &str, &str)> = vec![
        ("missing z", format!("{}1 2\n", head("property float x\nproperty float y\n")).into_bytes(), "vertex.z", "is missing"),
        (
            "integer x",
            format!("{}1 2 3\n", head("property uchar x\nproperty float y\nproperty float z\n")).into_bytes(),
            "vertex.x",
            "expected float or double",
        ),
        (
            "list y",
            format!("{}1 2 3\n", head("property float x\nproperty list uchar float y\nproperty float z\n")).into_bytes(),
            "vertex.y",
            "expected float or double",
        ),
        (
            "no vertices",
            b"ply\nformat ascii 1.0\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n".to_vec(),
            "vertex",
            "is missing",
        ),
        ("ascii too short", head(xyz).into_bytes(), "vertex", "ends after 0 of 1"),
        ("ascii not a number", format!("{}1 two 3\n", head(xyz)).into_bytes(), "vertex", "cannot be read"),
        (
            "binary truncated",
            {
                let mut b = b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n".to_vec();
                b.extend_from_slice(&[0; 16]);
                b
            },
            "vertex",
            "cannot be read",
        ),
        ("not PLY", b"OFF\n3 1 0\n".to_vec(), "(header)", "is not a readable PLY header"),
        ("no end of header", b"ply\nformat ascii 1.0\nelement vertex 1\n".to_vec(), "(header)", "PLY header"),
    ];
    for (name, bytes, key, says) in cases {
        let path = dir.path().join(format!("{}.ply", name.replace(' ', "_")));
        std::fs::write(&path, &bytes).unwrap();
        let r = std::panic::catch_unwind(|| assert_map_error(map_files::load_points(&path, &CUBE, 1.0), &path, key, says));
        assert!(r.is_ok(), "case {name:?} failed (see above)");
    }
    let missing = dir.path().join("nowhere.ply");
    assert_map_error(map_files::load_points(&missing, &CUBE, 1.0), &missing, "(file)", "cannot be read");
    let path = dir.path().join("ok.ply");
    std::fs::write(&path, ply_ascii("")).unwrap();
    let huge = Bounds { min: Vec3::zeros(), max: Vec3::repeat(1e6) };
    assert_map_error(map_files::load_points(&path, &huge, 0.01), &path, "(file)", "expected a smaller map");
}
