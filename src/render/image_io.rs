//! PNG files for renders: 16-bit depth, 8-bit RGB and gray, contact sheets.
//!
//! **Depth PNG scale**: 16-bit grayscale, value = round(z · scale) with the
//! default scale 10000 (1 object unit = 10000, i.e. 0.1 mm for a 1 m
//! object); 0 = background. The largest representable depth is
//! 65535 / scale = 6.5535 units at the default; deeper pixels are refused,
//! not clipped. The scale is stored in a `tEXt` chunk `viewdex-depth-scale`
//! and read back from it.

use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::{Path, PathBuf};

use super::{DepthImage, RgbImage};

/// Default depth PNG scale: stored value per object unit.
pub const DEPTH_PNG_SCALE: f64 = 10000.0;
/// `tEXt` keyword holding the depth scale.
pub const DEPTH_SCALE_KEY: &str = "viewdex-depth-scale";

/// Why an image could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum ImageIoError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: PNG error: {message}")]
    Png { path: PathBuf, message: String },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
}

fn png_err(path: &Path, e: impl std::fmt::Display) -> ImageIoError {
    ImageIoError::Png {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

fn invalid(path: &Path, message: String) -> ImageIoError {
    ImageIoError::Invalid {
        path: path.to_path_buf(),
        message,
    }
}

fn write_png(
    path: &Path,
    width: u32,
    height: u32,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
    text: Option<(&str, String)>,
) -> Result<(), ImageIoError> {
    let file = File::create(path).map_err(|source| ImageIoError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut enc = png::Encoder::new(BufWriter::new(file), width, height);
    enc.set_color(color);
    enc.set_depth(depth);
    if let Some((k, v)) = text {
        enc.add_text_chunk(k.to_string(), v)
            .map_err(|e| png_err(path, e))?;
    }
    let mut w = enc.write_header().map_err(|e| png_err(path, e))?;
    w.write_image_data(data).map_err(|e| png_err(path, e))?;
    w.finish().map_err(|e| png_err(path, e))
}

/// Depth in stored 16-bit units (see the module docs); `Err` names the
/// deepest pixel when it does not fit.
pub fn depth_to_u16(img: &DepthImage, scale: f64) -> Result<Vec<u16>, String> {
    if !(scale.is_finite() && scale > 0.0) {
        return Err(format!("depth scale {scale} must be positive"));
    }
    let max = img.data.iter().cloned().fold(0.0f32, f32::max) as f64;
    if max * scale > 65535.0 + 0.5 || img.data.iter().any(|d| !d.is_finite() || *d < 0.0) {
        return Err(format!(
            "depth {max:.4} exceeds the 16-bit PNG range {:.4} at scale {scale} (use a smaller scale)",
            65535.0 / scale
        ));
    }
    Ok(img
        .data
        .iter()
        .map(|&d| {
            if d > 0.0 {
                ((d as f64 * scale).round() as u16).max(1)
            } else {
                0
            }
        })
        .collect())
}

/// Writes a 16-bit grayscale depth PNG at `scale` units per object unit.
pub fn write_depth_png(path: &Path, img: &DepthImage, scale: f64) -> Result<(), ImageIoError> {
    let v = depth_to_u16(img, scale).map_err(|m| invalid(path, m))?;
    write_u16_png(path, img.width, img.height, &v, Some(scale))
}

/// Writes raw 16-bit grayscale values (e.g. a depth contact sheet).
pub fn write_u16_png(
    path: &Path,
    width: u32,
    height: u32,
    values: &[u16],
    scale: Option<f64>,
) -> Result<(), ImageIoError> {
    if values.len() != (width as usize) * (height as usize) {
        return Err(invalid(
            path,
            format!("{} values for {width}x{height}", values.len()),
        ));
    }
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_be_bytes()).collect();
    write_png(
        path,
        width,
        height,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &bytes,
        scale.map(|s| (DEPTH_SCALE_KEY, format!("{s}"))),
    )
}

/// Reads a depth PNG written by `write_depth_png`: (image, scale used).
pub fn read_depth_png(path: &Path) -> Result<(DepthImage, f64), ImageIoError> {
    let file = File::open(path).map_err(|source| ImageIoError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut reader = png::Decoder::new(BufReader::new(file))
        .read_info()
        .map_err(|e| png_err(path, e))?;
    let info = reader.info();
    if info.color_type != png::ColorType::Grayscale || info.bit_depth != png::BitDepth::Sixteen {
        return Err(invalid(path, "not a 16-bit grayscale PNG".into()));
    }
    let scale = info
        .uncompressed_latin1_text
        .iter()
        .find(|t| t.keyword == DEPTH_SCALE_KEY)
        .and_then(|t| t.text.parse::<f64>().ok())
        .filter(|s| *s > 0.0)
        .unwrap_or(DEPTH_PNG_SCALE);
    let mut buf = vec![0u8; reader.output_buffer_size()];
    let frame = reader.next_frame(&mut buf).map_err(|e| png_err(path, e))?;
    let data = buf[..frame.buffer_size()]
        .chunks_exact(2)
        .map(|b| (u16::from_be_bytes([b[0], b[1]]) as f64 / scale) as f32)
        .collect();
    Ok((
        DepthImage {
            width: frame.width,
            height: frame.height,
            data,
        },
        scale,
    ))
}

/// Writes an RGB8 PNG.
pub fn write_rgb_png(path: &Path, img: &RgbImage) -> Result<(), ImageIoError> {
    if img.data.len() != 3 * img.width as usize * img.height as usize {
        return Err(invalid(
            path,
            format!(
                "{} bytes for {}x{} RGB",
                img.data.len(),
                img.width,
                img.height
            ),
        ));
    }
    write_png(
        path,
        img.width,
        img.height,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        &img.data,
        None,
    )
}

/// Writes an 8-bit grayscale PNG.
pub fn write_gray_png(
    path: &Path,
    width: u32,
    height: u32,
    data: &[u8],
) -> Result<(), ImageIoError> {
    if data.len() != width as usize * height as usize {
        return Err(invalid(
            path,
            format!("{} bytes for {width}x{height} gray", data.len()),
        ));
    }
    write_png(
        path,
        width,
        height,
        png::ColorType::Grayscale,
        png::BitDepth::Eight,
        data,
        None,
    )
}

/// Reads any 8/16-bit gray, gray+alpha, RGB, RGBA or palette PNG as RGB8
/// (alpha dropped, 16 bits truncated): backgrounds and textures. Images over
/// [`MAX_PHOTO_PIXELS`] are refused from their header, before allocating.
pub fn read_rgb_png(path: &Path) -> Result<RgbImage, ImageIoError> {
    read_png_over(path, None)
}

/// As [`read_rgb_png`], compositing any alpha over `matte` when given.
fn read_png_over(path: &Path, matte: Option<[u8; 3]>) -> Result<RgbImage, ImageIoError> {
    let bytes = read_bounded(path, MAX_PHOTO_BYTES)?;
    decode_png_over(path, std::io::Cursor::new(&bytes[..]), matte)
}

/// Decodes a PNG from `src` (`path` names it in errors).
fn decode_png_over(
    path: &Path,
    src: impl std::io::BufRead + std::io::Seek,
    matte: Option<[u8; 3]>,
) -> Result<RgbImage, ImageIoError> {
    use crate::mesh::texture::{read_png_frame, PngError};
    let frame = read_png_frame(src, |w, h| {
        (w * h > MAX_PHOTO_PIXELS)
            .then(|| format!("{w}x{h} pixels is over the limit of {MAX_PHOTO_PIXELS}"))
    })
    .map_err(|e| match e {
        PngError::Decode(e) => png_err(path, e),
        PngError::Refused(m) => invalid(path, m),
        PngError::Palette => invalid(path, "palette PNG was not expanded".into()),
    })?;
    Ok(RgbImage {
        width: frame.width,
        height: frame.height,
        data: frame.to_rgb(matte),
    })
}

/// Largest photo `read_photo` decodes (pixels), checked against the header
/// before any pixel buffer is allocated (the limit textures have too).
pub const MAX_PHOTO_PIXELS: u64 = crate::mesh::texture::MAX_IMAGE_PIXELS;

/// What transparent parts of a photo become: mid grey, the mean of the
/// backgrounds the pose network was trained on, so a cut-out object on an
/// alpha PNG reads as an object on a plain wall rather than on black.
pub const PHOTO_MATTE: [u8; 3] = [128, 128, 128];

/// Reads `path` through the loader's one bounded reader for untrusted
/// files (`mesh::side::read_regular`): regular files only, checked before
/// opening and on the handle, so a FIFO or device never blocks or floods
/// the reader; at most `max_bytes`, counted while reading.
fn read_bounded(path: &Path, max_bytes: u64) -> Result<Vec<u8>, ImageIoError> {
    use crate::mesh::side::ReadError;
    crate::mesh::side::read_regular(path, max_bytes, false).map_err(|e| match e {
        ReadError::Io(source) => ImageIoError::Io {
            path: path.to_path_buf(),
            source,
        },
        ReadError::NotRegular(kind) => invalid(path, format!("not a regular file ({kind})")),
        ReadError::TooLarge { limit, .. } => {
            invalid(path, format!("over the limit of {limit} bytes"))
        }
    })
}

/// Reads a photo or crop for `query` / `pose`: PNG or baseline/progressive
/// JPEG (8/16-bit, grey, RGB, CMYK, palette), told apart by their magic
/// bytes, as RGB8. Alpha is composited over [`PHOTO_MATTE`]; a JPEG's EXIF
/// orientation is applied, so boxes and intrinsics refer to the picture as
/// viewers show it. Sizes are checked from the header before allocating.
pub fn read_photo(path: &Path) -> Result<RgbImage, ImageIoError> {
    decode_photo(path, &read_bounded(path, MAX_PHOTO_BYTES)?)
}

/// [`read_photo`] of bytes already in memory (`path` names them in errors).
pub fn decode_photo(path: &Path, bytes: &[u8]) -> Result<RgbImage, ImageIoError> {
    if bytes.starts_with(&[0x89, b'P', b'N', b'G']) {
        return decode_png_over(path, std::io::Cursor::new(bytes), Some(PHOTO_MATTE));
    }
    if !bytes.starts_with(&[0xFF, 0xD8]) {
        return Err(invalid(path, "not a PNG or JPEG image".into()));
    }
    // The JPEG decoder checks the header's size before allocating pixels.
    let t = crate::mesh::texture::decode_jpeg(bytes).map_err(|m| invalid(path, m))?;
    let img = RgbImage {
        width: t.width,
        height: t.height,
        data: t.rgb,
    };
    Ok(orient(img, exif_orientation(bytes)))
}

/// Largest photo file `read_photo` reads.
pub const MAX_PHOTO_BYTES: u64 = 256 << 20;

/// The EXIF orientation (1–8) of a JPEG, 1 when it has none: the APP1
/// "Exif" segment's TIFF IFD0 tag 0x0112. Any malformed part reads as 1.
pub fn exif_orientation(jpeg: &[u8]) -> u8 {
    let mut pos = 2;
    while pos + 4 <= jpeg.len() && jpeg[pos] == 0xFF {
        let marker = jpeg[pos + 1];
        if marker == 0xDA || marker == 0xD9 {
            break; // start of scan / end of image: no metadata after this
        }
        let len = u16::from_be_bytes([jpeg[pos + 2], jpeg[pos + 3]]) as usize;
        let Some(seg) = jpeg.get(pos + 4..pos + 2 + len) else {
            break;
        };
        if marker == 0xE1 && seg.starts_with(b"Exif\0\0") {
            return tiff_orientation(&seg[6..]).unwrap_or(1);
        }
        pos += 2 + len;
    }
    1
}

fn tiff_orientation(t: &[u8]) -> Option<u8> {
    let le = match t.get(..4)? {
        [b'I', b'I', 42, 0] => true,
        [b'M', b'M', 0, 42] => false,
        _ => return None,
    };
    let u16_at = |o: usize| -> Option<u16> {
        let b: [u8; 2] = t.get(o..o + 2)?.try_into().ok()?;
        Some(if le {
            u16::from_le_bytes(b)
        } else {
            u16::from_be_bytes(b)
        })
    };
    let u32_at = |o: usize| -> Option<u32> {
        let b: [u8; 4] = t.get(o..o + 4)?.try_into().ok()?;
        Some(if le {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        })
    };
    let ifd = u32_at(4)? as usize;
    let n = u16_at(ifd)? as usize;
    for i in 0..n.min(512) {
        let e = ifd + 2 + 12 * i;
        if u16_at(e)? == 0x0112 {
            let v = u16_at(e + 8)?;
            return (1..=8).contains(&v).then_some(v as u8);
        }
    }
    None
}

/// Turns an image stored with EXIF orientation `o` upright.
pub fn orient(img: RgbImage, o: u8) -> RgbImage {
    if o <= 1 || o > 8 {
        return img;
    }
    let (w, h) = (img.width as usize, img.height as usize);
    let swap = o >= 5;
    let (ow, oh) = if swap { (h, w) } else { (w, h) };
    let mut data = vec![0u8; w * h * 3];
    for y in 0..h {
        for x in 0..w {
            let (nx, ny) = match o {
                2 => (w - 1 - x, y),
                3 => (w - 1 - x, h - 1 - y),
                4 => (x, h - 1 - y),
                5 => (y, x),
                6 => (h - 1 - y, x),
                7 => (h - 1 - y, w - 1 - x),
                _ => (y, w - 1 - x),
            };
            let (s, d) = ((y * w + x) * 3, (ny * ow + nx) * 3);
            data[d..d + 3].copy_from_slice(&img.data[s..s + 3]);
        }
    }
    RgbImage {
        width: ow as u32,
        height: oh as u32,
        data,
    }
}

/// Depth for human eyes: near = white (255), far = dark (48), background
/// black (0), normalised over this image's depth range.
pub fn depth_vis(img: &DepthImage) -> Vec<u8> {
    let (mut lo, mut hi) = (f32::INFINITY, 0.0f32);
    for &d in img.data.iter().filter(|d| **d > 0.0) {
        lo = lo.min(d);
        hi = hi.max(d);
    }
    let span = (hi - lo).max(1e-12);
    img.data
        .iter()
        .map(|&d| {
            if d > 0.0 {
                (255.0 - 207.0 * (d - lo) / span).round().clamp(48.0, 255.0) as u8
            } else {
                0
            }
        })
        .collect()
}

/// A grid of equally sized tiles (`channels` values per pixel), `cols`
/// per row, separated by `sep`-pixel lines of `sep_value`. Returns
/// (width, height, pixels); an empty list gives one blank tile.
pub fn contact_sheet<T: Copy>(
    tiles: &[&[T]],
    tile_w: usize,
    tile_h: usize,
    channels: usize,
    cols: usize,
    sep: usize,
    sep_value: T,
) -> (usize, usize, Vec<T>) {
    let cols = cols.clamp(1, tiles.len().max(1));
    let rows = tiles.len().div_ceil(cols).max(1);
    let w = cols * tile_w + (cols - 1) * sep;
    let h = rows * tile_h + (rows - 1) * sep;
    let mut out = vec![sep_value; w * h * channels];
    for (k, tile) in tiles.iter().enumerate() {
        let (r, c) = (k / cols, k % cols);
        let (x0, y0) = (c * (tile_w + sep), r * (tile_h + sep));
        for y in 0..tile_h {
            // A tile of the wrong size leaves its missing rows as separator.
            let Some(src) = tile.get(y * tile_w * channels..(y + 1) * tile_w * channels) else {
                break;
            };
            let d = ((y0 + y) * w + x0) * channels;
            out[d..d + tile_w * channels].copy_from_slice(src);
        }
    }
    (w, h, out)
}
