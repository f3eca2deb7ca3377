//! One PNG writer for every picture and image `hestia` writes (the dataset's gray images
//! and depth maps, the mesh's renderings, the plots).

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use thiserror::Error;

/// Why a PNG was not written.
#[derive(Debug, Error)]
pub enum PngError {
    /// The file could not be created.
    #[error("{path}: {source}")]
    Create {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The PNG could not be encoded or written.
    #[error("{path}: {source}")]
    Encode {
        /// The file.
        path: PathBuf,
        /// Why.
        source: png::EncodingError,
    },
}

/// A PNG's pixel format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PngFormat {
    /// 8-bit gray.
    Gray8,
    /// 16-bit gray (big-endian in the file, as PNG stores it; pass native values).
    Gray16,
    /// 8-bit RGB.
    Rgb8,
}

/// Writes a PNG of `width x height` pixels of `format` from row-major `data` (bytes; two
/// per pixel for [`PngFormat::Gray16`], big-endian).
pub fn write_png(
    path: &Path,
    width: u32,
    height: u32,
    format: PngFormat,
    data: &[u8],
) -> Result<(), PngError> {
    let file = File::create(path).map_err(|source| PngError::Create {
        path: path.to_owned(),
        source,
    })?;
    let mut enc = png::Encoder::new(BufWriter::new(file), width, height);
    let (colour, depth) = match format {
        PngFormat::Gray8 => (png::ColorType::Grayscale, png::BitDepth::Eight),
        PngFormat::Gray16 => (png::ColorType::Grayscale, png::BitDepth::Sixteen),
        PngFormat::Rgb8 => (png::ColorType::Rgb, png::BitDepth::Eight),
    };
    enc.set_color(colour);
    enc.set_depth(depth);
    let png_at = |source| PngError::Encode {
        path: path.to_owned(),
        source,
    };
    let mut w = enc.write_header().map_err(png_at)?;
    w.write_image_data(data).map_err(png_at)?;
    w.finish().map_err(png_at)
}
