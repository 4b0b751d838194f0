//! Shared look of every plot and heatmap: the embedded font (no system fonts needed).

use std::sync::Once;

/// DejaVu Sans, embedded so that plots render the same on every machine (licence in `assets/`).
const FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// The font family name to use in plotters text styles.
pub const FONT_FAMILY: &str = "sans-serif";

/// Registers the embedded font with plotters; call before drawing text (cheap after the first call).
pub fn register_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        use plotters::style::FontStyle;
        for style in [FontStyle::Normal, FontStyle::Bold, FontStyle::Italic, FontStyle::Oblique] {
            if plotters::style::register_font(FONT_FAMILY, style, FONT).is_err() {
                panic!("the embedded font assets/DejaVuSans.ttf is not a valid TrueType file");
            }
        }
    });
}
