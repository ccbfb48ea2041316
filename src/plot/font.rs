//! The one font every plot uses, compiled in so that no system font is needed at run time.

use std::sync::OnceLock;

use plotters::style::FontStyle;

/// DejaVu Sans (Bitstream Vera licence, `font/LICENSE-DejaVu.txt`).
static DEJAVU_SANS_TTF: &[u8] = include_bytes!("font/DejaVuSans.ttf");

/// The family name the plots ask for; plotters' `FontFamily::SansSerif` spells it this way.
pub(super) const FAMILY: &str = "sans-serif";

static REGISTERED: OnceLock<bool> = OnceLock::new();

/// Registers the embedded font with plotters' ab_glyph table, once per process.
pub(super) fn register() -> Result<(), ()> {
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FAMILY, FontStyle::Normal, DEJAVU_SANS_TTF).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(())
    }
}
