//! ROS map_server occupancy grids: a YAML file naming an image (PGM or PNG), read as
//! `nav2_map_server` reads them (MAPS.md).

use std::borrow::Cow;
use std::io::Cursor;
use std::path::{Path, PathBuf};

use image::{DynamicImage, ImageDecoder, ImageReader, Limits};
use saphyr::{LoadableYamlNode, Scalar, Yaml};

use super::{cell_count, check_memory, read_file, read_yaml_text};
use crate::error::{PermapError, Result};
use crate::scene::{Cell, MapSource, OccupancyMap, Vec3};

/// The most decoded bytes per file byte any supported image format can give (deflate's ratio is at
/// most 1032:1).
const MAX_EXPANSION: u64 = 1100;

/// How pixel values become cells (map_server's `mode`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum MapMode {
    /// Occupied, free or unknown by the thresholds.
    #[default]
    Trinary,
    /// As trinary, with every pixel that is not fully opaque unknown.
    Scale,
    /// The pixel value itself, as a percentage (over 100 unknown).
    Raw,
}

/// The keys of a map_server YAML file that permap reads (every other key is ignored).
#[derive(Clone, Debug, PartialEq)]
pub struct RosMapYaml {
    /// The image, resolved against the YAML's folder.
    pub image: PathBuf,
    pub resolution: f64,
    /// `[x, y, yaw]` of the lower-left pixel's lower-left corner; the yaw is 0.
    pub origin: [f64; 3],
    pub negate: bool,
    pub occupied_thresh: f64,
    pub free_thresh: f64,
    pub mode: MapMode,
}

/// Reads a map_server YAML file and its image.
pub fn load_occupancy(yaml: impl AsRef<Path>) -> Result<OccupancyMap> {
    let yaml = yaml.as_ref();
    let meta = parse_yaml(&read_yaml_text(yaml)?, yaml)?;
    let bytes = read_file(&meta.image, "image")?;
    let mut map = decode_image(&meta, &bytes, &meta.image)?;
    map.source = MapSource::Occupancy { yaml: yaml.to_path_buf() };
    Ok(map)
}

/// Parses the text of a map_server YAML file; `file` names it in errors and its folder is where a
/// relative `image` path starts.
pub fn parse_yaml(text: &str, file: &Path) -> Result<RosMapYaml> {
    let err = |key: &str, msg: String| PermapError::map(file, key, msg);
    let docs = Yaml::load_from_str(text).map_err(|e| err("(file)", format!("is not valid YAML: {e}")))?;
    let doc = match docs.as_slice() {
        [doc] if doc.is_mapping() => doc,
        [_] => return Err(err("(file)", "is not a YAML mapping of keys to values".into())),
        [] => {
            return Err(err(
                "(file)",
                "is empty; expected the keys image, resolution, origin, negate, occupied_thresh and free_thresh".into(),
            ));
        }
        _ => return Err(err("(file)", format!("holds {} YAML documents; expected one", docs.len()))),
    };
    let get = |key: &str| doc.as_mapping_get(key).ok_or_else(|| err(key, "is missing".into()));

    let image = match scalar_text(get("image")?) {
        Some(s) if !s.is_empty() => PathBuf::from(s.as_ref()),
        _ => return Err(err("image", "expected the image's path (a non-empty string)".into())),
    };
    let image = if image.is_absolute() { image } else { file.parent().unwrap_or(Path::new("")).join(image) };

    let resolution = number(get("resolution")?).ok_or_else(|| err("resolution", "expected a number".into()))?;
    if !(resolution.is_finite() && resolution > 0.0) {
        return Err(err("resolution", format!("{resolution} is not a finite number > 0 (metres per pixel)")));
    }

    let origin_node = get("origin")?;
    let origin_items = origin_node.as_vec().ok_or_else(|| err("origin", "expected a list [x, y, yaw]".into()))?;
    if origin_items.len() != 3 {
        return Err(err("origin", format!("has {} values; expected 3, [x, y, yaw]", origin_items.len())));
    }
    let mut origin = [0.0; 3];
    for (i, item) in origin_items.iter().enumerate() {
        origin[i] = number(item)
            .filter(|x| x.is_finite())
            .ok_or_else(|| err(&format!("origin[{i}]"), "expected a finite number".into()))?;
    }
    if origin[2] != 0.0 {
        return Err(err(
            "origin[2]",
            format!("the yaw {} is not supported; permap reads maps whose yaw is 0 (rotate the image instead)", origin[2]),
        ));
    }

    let negate = boolean(get("negate")?).ok_or_else(|| err("negate", "expected 0 or 1 (or true or false)".into()))?;

    let threshold = |key: &str| -> Result<f64> {
        let v = number(get(key)?).ok_or_else(|| err(key, "expected a number".into()))?;
        if !(0.0..=1.0).contains(&v) {
            return Err(err(key, format!("{v} is outside [0, 1]")));
        }
        Ok(v)
    };
    let occupied_thresh = threshold("occupied_thresh")?;
    let free_thresh = threshold("free_thresh")?;
    if free_thresh >= occupied_thresh {
        return Err(err("free_thresh", format!("{free_thresh} is not below occupied_thresh = {occupied_thresh}")));
    }

    let mode = match doc.as_mapping_get("mode") {
        None => MapMode::Trinary,
        Some(node) => match scalar_text(node).as_deref() {
            Some("trinary") => MapMode::Trinary,
            Some("scale") => MapMode::Scale,
            Some("raw") => MapMode::Raw,
            _ => return Err(err("mode", "expected trinary, scale or raw".into())),
        },
    };
    Ok(RosMapYaml { image, resolution, origin, negate, occupied_thresh, free_thresh, mode })
}

/// Decodes the image of a map (its bytes; `image_file` names it in errors) into the map's cells,
/// image row 0 at the top.
pub fn decode_image(meta: &RosMapYaml, bytes: &[u8], image_file: &Path) -> Result<OccupancyMap> {
    let err = |msg: String| PermapError::map(image_file, "image", msg);
    let mut reader =
        ImageReader::new(Cursor::new(bytes)).with_guessed_format().map_err(|e| err(format!("cannot be read: {e}")))?;
    if reader.format().is_none() {
        return Err(err("is not an image; expected a PGM (P2 or P5) or PNG file".into()));
    }
    // Sizes are checked here against the cap and the memory, not by the decoder's own limits.
    reader.limits(Limits::no_limits());
    let decoder = reader.into_decoder().map_err(|e| err(format!("is not a readable image: {e}")))?;
    let (w, h) = decoder.dimensions();
    let n = cell_count(&[w as u64, h as u64], image_file, "image")?;
    check_memory(decoder.total_bytes() as u128 + n as u128, image_file, "image", &format!("a {w} x {h} map"))?;
    // No image format packs more than ~1 000 pixel bytes into one file byte (deflate's limit), so
    // a header claiming more is a truncated file, refused before its buffer is allocated.
    if decoder.total_bytes() > MAX_EXPANSION * bytes.len() as u64 {
        return Err(err(format!("claims {w} x {h} pixels, more than its {} bytes can hold (it is truncated)", bytes.len())));
    }
    let img = DynamicImage::from_decoder(decoder).map_err(|e| err(format!("cannot be decoded: {e}")))?;
    let cells = classify(meta, &img)
        .ok_or_else(|| err(format!("has the pixel type {:?}; expected 8- or 16-bit grey or RGB(A)", img.color())))?;
    let origin = Vec3::new(meta.origin[0], meta.origin[1], 0.0);
    let size = [w as usize, h as usize, 1];
    OccupancyMap::new(2, size, origin, meta.resolution, cells).map_err(|e| err(e.to_string()))
}

/// The cells of `img` (rows flipped so that row 0 is the bottom), or `None` for a float image.
fn classify(meta: &RosMapYaml, img: &DynamicImage) -> Option<Vec<Cell>> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let has_alpha = img.color().has_alpha();
    let channels = img.color().channel_count() as usize;
    match img {
        DynamicImage::ImageLuma8(_) | DynamicImage::ImageLumaA8(_) | DynamicImage::ImageRgb8(_) | DynamicImage::ImageRgba8(_) => {
            Some(cells_of(meta, img.as_bytes(), w, h, channels, has_alpha, u8::MAX as u32, |s| s as u32))
        }
        DynamicImage::ImageLuma16(b) => {
            Some(cells_of(meta, b.as_raw(), w, h, channels, has_alpha, u16::MAX as u32, |s| s as u32))
        }
        DynamicImage::ImageLumaA16(b) => {
            Some(cells_of(meta, b.as_raw(), w, h, channels, has_alpha, u16::MAX as u32, |s| s as u32))
        }
        DynamicImage::ImageRgb16(b) => Some(cells_of(meta, b.as_raw(), w, h, channels, has_alpha, u16::MAX as u32, |s| s as u32)),
        DynamicImage::ImageRgba16(b) => {
            Some(cells_of(meta, b.as_raw(), w, h, channels, has_alpha, u16::MAX as u32, |s| s as u32))
        }
        _ => None,
    }
}

/// Classifies each pixel of interleaved `samples` (`channels` per pixel, the last one alpha when
/// `has_alpha`, values up to `max`).
#[allow(clippy::too_many_arguments)]
fn cells_of<S: Copy>(
    meta: &RosMapYaml,
    samples: &[S],
    w: usize,
    h: usize,
    channels: usize,
    has_alpha: bool,
    max: u32,
    value: impl Fn(S) -> u32,
) -> Vec<Cell> {
    let colours = if has_alpha { channels - 1 } else { channels };
    let mut cells = vec![Cell::Unknown; w * h];
    for (i, row) in samples.chunks_exact(w * channels).enumerate() {
        let out = &mut cells[(h - 1 - i) * w..(h - i) * w];
        for (cell, px) in out.iter_mut().zip(row.chunks_exact(channels)) {
            let sum: u32 = px[..colours].iter().map(|&s| value(s)).sum();
            let opaque = !has_alpha || value(px[channels - 1]) == max;
            // A grey pixel has one colour channel standing for three equal ones: the mean is the same.
            *cell = pixel_cell(meta, sum as f64 / (colours as f64 * max as f64), opaque);
        }
    }
    cells
}

/// One pixel's cell from its shade (the mean of its colour channels, in [0, 1]) and whether it is
/// fully opaque.
pub fn pixel_cell(meta: &RosMapYaml, shade: f64, opaque: bool) -> Cell {
    let by_thresholds = |p: f64, occupied: f64, free: f64| {
        if p > occupied {
            Cell::Occupied
        } else if p < free {
            Cell::Free
        } else {
            Cell::Unknown
        }
    };
    match meta.mode {
        MapMode::Trinary | MapMode::Scale => {
            if meta.mode == MapMode::Scale && !opaque {
                return Cell::Unknown;
            }
            let p = if meta.negate { shade } else { 1.0 - shade };
            by_thresholds(p, meta.occupied_thresh, meta.free_thresh)
        }
        MapMode::Raw => {
            let v = (shade * 255.0).round();
            if v > 100.0 { Cell::Unknown } else { by_thresholds(v, 100.0 * meta.occupied_thresh, 100.0 * meta.free_thresh) }
        }
    }
}

/// The text of a scalar node (yaml-cpp reads every scalar from its text).
fn scalar_text<'a>(node: &'a Yaml) -> Option<Cow<'a, str>> {
    match node {
        Yaml::Value(Scalar::String(s)) => Some(Cow::Borrowed(s.as_ref())),
        Yaml::Value(Scalar::Integer(i)) => Some(Cow::Owned(i.to_string())),
        Yaml::Value(Scalar::FloatingPoint(f)) => Some(Cow::Owned(f.to_string())),
        Yaml::Value(Scalar::Boolean(b)) => Some(Cow::Owned(b.to_string())),
        _ => None,
    }
}

/// A number: an integer, a float, or a string that reads as one (as yaml-cpp's `as<double>`).
fn number(node: &Yaml) -> Option<f64> {
    match node {
        Yaml::Value(Scalar::Integer(i)) => Some(*i as f64),
        Yaml::Value(Scalar::FloatingPoint(f)) => Some(f.into_inner()),
        Yaml::Value(Scalar::String(s)) => s.trim().parse().ok(),
        _ => None,
    }
}

/// `negate`: 0 or 1, or a boolean as yaml-cpp spells it (true/false, yes/no, on/off).
fn boolean(node: &Yaml) -> Option<bool> {
    match node {
        Yaml::Value(Scalar::Integer(0)) => Some(false),
        Yaml::Value(Scalar::Integer(1)) => Some(true),
        Yaml::Value(Scalar::Boolean(b)) => Some(*b),
        Yaml::Value(Scalar::String(s)) => match s.as_ref() {
            "y" | "Y" | "yes" | "Yes" | "YES" | "true" | "True" | "TRUE" | "on" | "On" | "ON" => Some(true),
            "n" | "N" | "no" | "No" | "NO" | "false" | "False" | "FALSE" | "off" | "Off" | "OFF" => Some(false),
            _ => None,
        },
        _ => None,
    }
}
