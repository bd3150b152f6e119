//! PNG encoding of rendered images, by the `png` crate (pure Rust, its deflate pinned by
//! `Cargo.lock`: the same pixels give the same bytes on every machine the wheel runs on).

use std::io::Cursor;

use pyo3::prelude::*;
use pyo3::types::PyBytes;

use crate::errors::settings_error;

/// An 8-bit image (`channels` 1: grey, 2: grey + alpha, 3: RGB, 4: RGBA; rows top first,
/// `width * channels` bytes each) as PNG bytes: no metadata, filter "none" on every row, deflate
/// at zlib-style `level` (1..=9). Encoded with the GIL released.
#[pyfunction]
pub(crate) fn png_encode<'py>(
    py: Python<'py>,
    pixels: &[u8],
    width: i64,
    height: i64,
    channels: i64,
    level: i64,
) -> PyResult<Bound<'py, PyBytes>> {
    let colour = match channels {
        1 => png::ColorType::Grayscale,
        2 => png::ColorType::GrayscaleAlpha,
        3 => png::ColorType::Rgb,
        4 => png::ColorType::Rgba,
        _ => return Err(settings_error(format!("a PNG image has 1 to 4 channels, got {channels}"))),
    };
    // PNG sizes are 31-bit (the format's own limit)
    const MAX_SIDE: i64 = (1 << 31) - 1;
    if !(1..=MAX_SIDE).contains(&width) || !(1..=MAX_SIDE).contains(&height) {
        return Err(settings_error(format!(
            "a PNG image needs a size of 1 to {MAX_SIDE} pixels a side, got {width}x{height}"
        )));
    }
    if !(1..=9).contains(&level) {
        return Err(settings_error(format!("PNG compression level must be 1 to 9, got {level}")));
    }
    let expected = width as u128 * height as u128 * channels as u128;
    if pixels.len() as u128 != expected {
        return Err(settings_error(format!(
            "a {width}x{height} image of {channels} channels has {expected} bytes, got {}",
            pixels.len()
        )));
    }
    let (width, height, level) = (width as u32, height as u32, level as u8);
    let encoded = py.detach(|| {
        let mut out = Vec::with_capacity(pixels.len() / 8 + 1024);
        let mut encoder = png::Encoder::new(Cursor::new(&mut out), width, height);
        encoder.set_color(colour);
        encoder.set_depth(png::BitDepth::Eight);
        encoder.set_deflate_compression(png::DeflateCompression::Level(level));
        encoder.set_filter(png::Filter::NoFilter);
        let mut writer = encoder.write_header()?;
        writer.write_image_data(pixels)?;
        writer.finish()?;
        Ok::<_, png::EncodingError>(out)
    });
    match encoded {
        Ok(out) => Ok(PyBytes::new(py, &out)),
        Err(e) => Err(settings_error(format!("PNG encoding failed: {e}"))),
    }
}
