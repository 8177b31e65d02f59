//! Decoding diffuse textures (PNG, JPEG, SGI) into RGB8, and finding texture
//! files whose paths were written on another machine.

use std::path::Path;

use super::side::{SideError, SideFiles, SidePath};
use super::Texture;

/// Largest image decoded (pixels): PNG and JPEG headers are checked against
/// it before any pixel buffer is allocated (a 100-byte header may claim
/// 65535 × 65535 pixels, 17 GB of RGBA, and a failed allocation aborts).
pub const MAX_IMAGE_PIXELS: u64 = 100_000_000;

/// Decodes PNG, JPEG or SGI bytes (told apart by their magic bytes) into
/// RGB8, refusing images over [`MAX_IMAGE_PIXELS`] from their headers.
pub fn decode(bytes: &[u8]) -> Result<Texture, String> {
    decode_limited(bytes, MAX_IMAGE_PIXELS)
}

/// [`decode`] with a lower pixel cap (`max_pixels`, itself capped at
/// [`MAX_IMAGE_PIXELS`]): what is left of a model's texture budget.
pub fn decode_limited(bytes: &[u8], max_pixels: u64) -> Result<Texture, String> {
    let max_pixels = max_pixels.min(MAX_IMAGE_PIXELS);
    if bytes.starts_with(&[0x89, b'P', b'N', b'G']) {
        decode_png(bytes, max_pixels)
    } else if bytes.starts_with(&[0xFF, 0xD8]) {
        decode_jpeg_limited(bytes, max_pixels)
    } else if bytes.starts_with(&SGI_MAGIC) {
        decode_sgi(bytes, max_pixels)
    } else {
        Err("not a PNG, JPEG or SGI image".into())
    }
}

/// The SGI image format's magic number (474, big-endian): the `.rgb`/`.rgba`
/// textures of AC3D models (TORCS cars among them).
const SGI_MAGIC: [u8; 2] = [0x01, 0xDA];

/// Decodes an SGI image (Haeberli's format: a 512-byte header, channels
/// stored one after another, rows bottom to top; verbatim or run-length
/// encoded per row) of 8 bits a channel: 1 channel is grey, 2 grey and
/// alpha, 3 RGB, 4 RGBA (alpha dropped). Every offset and run is checked.
fn decode_sgi(bytes: &[u8], max_pixels: u64) -> Result<Texture, String> {
    let u16_at = |o: usize| {
        bytes
            .get(o..o + 2)
            .map(|b| u16::from_be_bytes([b[0], b[1]]))
    };
    let u32_at = |o: usize| {
        bytes
            .get(o..o + 4)
            .map(|b| u32::from_be_bytes([b[0], b[1], b[2], b[3]]))
    };
    if bytes.len() < 512 {
        return Err("SGI: shorter than its 512-byte header".into());
    }
    let (storage, bpc) = (bytes[2], bytes[3]);
    let dimension = u16_at(4).unwrap_or(0);
    let (w, h) = (
        u16_at(6).unwrap_or(0) as usize,
        u16_at(8).unwrap_or(0) as usize,
    );
    let channels = match dimension {
        1 | 2 => 1,
        _ => u16_at(10).unwrap_or(0) as usize,
    };
    let h = if dimension == 1 { 1 } else { h };
    if bpc != 1 {
        return Err(format!("SGI: {bpc} bytes a channel (only 1 is read)"));
    }
    if !(1..=4).contains(&channels) {
        return Err(format!("SGI: {channels} channels (1 to 4 are read)"));
    }
    if let Some(e) = over_limit("SGI", w as u64, h as u64, max_pixels) {
        return Err(e);
    }
    // The data (verbatim) or the row tables (run-length) must be in the
    // file before the planes are allocated.
    let need = match storage {
        0 => 512 + channels * w * h,
        _ => 512 + 8 * channels * h,
    };
    if bytes.len() < need {
        return Err(format!(
            "SGI: {} bytes, its header's {w}×{h}×{channels} needs {need}",
            bytes.len()
        ));
    }
    // Planar, bottom row first: plane[c][(h − 1 − y) · w + x] is (x, y) from the top.
    let mut planes = vec![0u8; channels * w * h];
    match storage {
        0 => {
            planes.copy_from_slice(&bytes[512..need]);
        }
        1 => {
            let rows = h * channels;
            for r in 0..rows {
                let start = u32_at(512 + 4 * r).ok_or("SGI: row table cut short")? as usize;
                let len = u32_at(512 + 4 * (rows + r)).ok_or("SGI: row table cut short")? as usize;
                let src = bytes
                    .get(start..start.saturating_add(len))
                    .ok_or_else(|| format!("SGI: row {r} lies outside the file"))?;
                let row = &mut planes[r * w..(r + 1) * w];
                unrle_row(src, row).map_err(|e| format!("SGI: row {r}: {e}"))?;
            }
        }
        s => return Err(format!("SGI: unknown storage {s}")),
    }
    let mut rgb = vec![0u8; w * h * 3];
    for y in 0..h {
        for x in 0..w {
            let at = |c: usize| planes[c * w * h + (h - 1 - y) * w + x];
            let px = match channels {
                1 | 2 => [at(0); 3],
                _ => [at(0), at(1), at(2)],
            };
            rgb[3 * (y * w + x)..3 * (y * w + x) + 3].copy_from_slice(&px);
        }
    }
    Ok(Texture {
        width: w as u32,
        height: h as u32,
        rgb,
    })
}

/// One run-length encoded SGI row into `row`: a count byte (low 7 bits; 0
/// ends the row), then that many literal bytes when its high bit is set,
/// else one byte repeated; the row must come out exactly full.
fn unrle_row(src: &[u8], row: &mut [u8]) -> Result<(), String> {
    let (mut i, mut o) = (0usize, 0usize);
    while let Some(&c) = src.get(i) {
        i += 1;
        let n = (c & 0x7F) as usize;
        if n == 0 {
            break;
        }
        let dst = row
            .get_mut(o..o + n)
            .ok_or("a run goes past the end of the row")?;
        if c & 0x80 != 0 {
            dst.copy_from_slice(src.get(i..i + n).ok_or("a literal run is cut short")?);
            i += n;
        } else {
            dst.fill(*src.get(i).ok_or("a repeat run is cut short")?);
            i += 1;
        }
        o += n;
    }
    if o != row.len() {
        return Err(format!("{o} of {} pixels", row.len()));
    }
    Ok(())
}

/// The error for an image of `w` × `h` pixels over `max`, or `None`.
fn over_limit(what: &str, w: u64, h: u64, max: u64) -> Option<String> {
    let n = w * h;
    (n == 0 || n > max).then(|| {
        if n == 0 {
            format!("{what} of {w}x{h} pixels is empty")
        } else {
            format!("{what} of {w}x{h} pixels is over the limit of {max} pixels (refused before decoding)")
        }
    })
}

fn decode_png(bytes: &[u8], max_pixels: u64) -> Result<Texture, String> {
    // The header (IHDR) comes first: check its size before the decoder
    // reads anything else.
    let be = |o: usize| {
        bytes
            .get(o..o + 4)
            .map(|b| u32::from_be_bytes([b[0], b[1], b[2], b[3]]) as u64)
    };
    if let (Some(w), Some(h), Some(b"IHDR")) = (be(16), be(20), bytes.get(12..16)) {
        if let Some(e) = over_limit("PNG", w, h, max_pixels) {
            return Err(e);
        }
    }
    let frame = read_png_frame(std::io::Cursor::new(bytes), |w, h| {
        over_limit("PNG", w, h, max_pixels)
    })
    .map_err(|e| match e {
        PngError::Decode(e) => format!("PNG: {e}"),
        PngError::Refused(m) => m,
        PngError::Palette => "PNG: palette not expanded".into(),
    })?;
    if frame.bit_depth != png::BitDepth::Eight {
        return Err(format!("PNG: unexpected bit depth {:?}", frame.bit_depth));
    }
    let rgb = frame.to_rgb(None);
    if rgb.len() != frame.width as usize * frame.height as usize * 3 {
        return Err("image data shorter than its size".into());
    }
    Ok(Texture {
        width: frame.width,
        height: frame.height,
        rgb,
    })
}

/// A PNG's first frame, palette and low bit depths expanded and 16 bits
/// stripped (so 8 bits a channel): what textures and `render::image_io`'s
/// photos and backgrounds decode through.
pub(crate) struct PngFrame {
    pub width: u32,
    pub height: u32,
    pub bit_depth: png::BitDepth,
    /// 1 grey, 2 grey + alpha, 3 RGB, 4 RGBA.
    channels: usize,
    /// Bytes of one row in `data`.
    line: usize,
    data: Vec<u8>,
}

/// Why [`read_png_frame`] failed; each caller words it its own way.
pub(crate) enum PngError {
    Decode(png::DecodingError),
    /// The header's size, refused by the caller's check.
    Refused(String),
    /// A palette left unexpanded (the decoder expands palettes).
    Palette,
}

/// Decodes the first frame of the PNG in `src`. `check(width, height)`
/// sees the header's size before any pixel buffer is allocated and may
/// refuse it (`Some(message)`).
pub(crate) fn read_png_frame(
    src: impl std::io::BufRead + std::io::Seek,
    check: impl FnOnce(u64, u64) -> Option<String>,
) -> Result<PngFrame, PngError> {
    let mut dec = png::Decoder::new(src);
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = dec.read_info().map_err(PngError::Decode)?;
    let (w, h) = reader.info().size();
    if let Some(e) = check(w as u64, h as u64) {
        return Err(PngError::Refused(e));
    }
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).map_err(PngError::Decode)?;
    let channels = match info.color_type {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        png::ColorType::Indexed => return Err(PngError::Palette),
    };
    buf.truncate(info.buffer_size());
    Ok(PngFrame {
        width: info.width,
        height: info.height,
        bit_depth: info.bit_depth,
        channels,
        line: info.line_size,
        data: buf,
    })
}

impl PngFrame {
    /// The pixels as RGB8, row by row: grey repeated, alpha dropped or, with
    /// `matte`, composited over it. Shorter than width × height × 3 only
    /// when the decoder returned less than its size says.
    pub(crate) fn to_rgb(&self, matte: Option<[u8; 3]>) -> Vec<u8> {
        let (ch, width) = (self.channels, self.width as usize);
        let mut rgb = Vec::with_capacity(width * self.height as usize * 3);
        if width == 0 {
            return rgb;
        }
        for row in self.data.chunks(self.line) {
            for p in row[..(width * ch).min(row.len())].chunks_exact(ch) {
                let c = if ch < 3 {
                    [p[0], p[0], p[0]]
                } else {
                    [p[0], p[1], p[2]]
                };
                let alpha = match ch {
                    2 => Some(p[1]),
                    4 => Some(p[3]),
                    _ => None,
                };
                match (matte, alpha) {
                    (Some(m), Some(a)) => {
                        let mix = |c: u8, m: u8| {
                            ((c as u32 * a as u32 + m as u32 * (255 - a as u32) + 127) / 255) as u8
                        };
                        rgb.extend_from_slice(&[mix(c[0], m[0]), mix(c[1], m[1]), mix(c[2], m[2])]);
                    }
                    _ => rgb.extend_from_slice(&c),
                }
            }
        }
        rgb
    }
}

/// Decodes a baseline or progressive JPEG (grey, RGB or CMYK) into RGB8,
/// refusing from its header one over [`MAX_IMAGE_PIXELS`] or empty.
/// The most pixels a JPEG can carry per byte of file. Even a flat image
/// costs at least a bit per 8×8 block (a progressive DC scan; baseline needs
/// several), i.e. ≤ 512 pixels a byte; a file claiming more is truncated or
/// crafted, and decoding it would cost seconds of CPU for a few hundred
/// bytes (found by the `photo` fuzz target: 622 bytes claiming 4160×16639).
pub const MAX_JPEG_PIXELS_PER_BYTE: u64 = 4096;

pub fn decode_jpeg(bytes: &[u8]) -> Result<Texture, String> {
    decode_jpeg_limited(bytes, MAX_IMAGE_PIXELS)
}

fn decode_jpeg_limited(bytes: &[u8], max_pixels: u64) -> Result<Texture, String> {
    let mut dec = jpeg_decoder::Decoder::new(std::io::Cursor::new(bytes));
    // The decoder's own cap too (4 bytes a pixel: CMYK), in case a later
    // frame header disagrees with the first.
    dec.set_max_decoding_buffer_size(usize::try_from(max_pixels * 4).unwrap_or(usize::MAX));
    dec.read_info().map_err(|e| format!("JPEG: {e}"))?;
    let info = dec.info().ok_or("JPEG: no image info")?;
    if let Some(e) = over_limit("JPEG", info.width as u64, info.height as u64, max_pixels) {
        return Err(e);
    }
    let claimed = info.width as u64 * info.height as u64;
    if claimed > MAX_JPEG_PIXELS_PER_BYTE * bytes.len() as u64 {
        return Err(format!(
            "JPEG of {}x{} pixels in {} bytes: truncated or crafted (refused before decoding)",
            info.width,
            info.height,
            bytes.len()
        ));
    }
    let pixels = dec.decode().map_err(|e| format!("JPEG: {e}"))?;
    let (w, h) = (info.width as usize, info.height as usize);
    let px = w * h;
    let rgb = match info.pixel_format {
        jpeg_decoder::PixelFormat::L8 => pixels.iter().flat_map(|&g| [g, g, g]).collect(),
        jpeg_decoder::PixelFormat::L16 => pixels
            .chunks_exact(2)
            .flat_map(|g| [g[0], g[0], g[0]])
            .collect(),
        jpeg_decoder::PixelFormat::RGB24 => pixels,
        jpeg_decoder::PixelFormat::CMYK32 => pixels
            .chunks_exact(4)
            .flat_map(|c| {
                let k = 255 - c[3] as u32;
                let f = |v: u8| ((255 - v as u32) * k / 255) as u8;
                [f(c[0]), f(c[1]), f(c[2])]
            })
            .collect::<Vec<u8>>(),
    };
    if rgb.len() != px * 3 {
        return Err("JPEG: pixel data does not match its size".into());
    }
    Ok(Texture {
        width: w as u32,
        height: h as u32,
        rgb,
    })
}

/// Finds a texture named in a material file: as written, with Windows
/// separators turned round, and by its bare file name in `dir`, in
/// `dir/images` and in `dir/../images` (ShapeNet's MTLs often carry
/// absolute paths from the authoring machine, or options such as
/// `-s 1 1 1` before the name). Only candidates inside the model's trees
/// count (`side`); when none is found, the error is a refusal if a name as
/// written points at a file that may not be read (outside, a FIFO), else
/// "not found" for the name as written.
pub(crate) fn resolve(dir: &Path, name: &str, side: &SideFiles) -> Result<SidePath, SideError> {
    let name = name.trim();
    let slashed = name.replace('\\', "/");
    // (directory, name, written by the author rather than a fallback)
    let mut candidates: Vec<(&Path, String, bool)> =
        vec![(dir, name.to_string(), true), (dir, slashed.clone(), true)];
    let parent = dir.parent();
    if let Some(last) = slashed.split_whitespace().last() {
        candidates.push((dir, last.to_string(), true));
        if let Some(base) = Path::new(last).file_name().and_then(|b| b.to_str()) {
            candidates.push((dir, base.to_string(), false));
            candidates.push((dir, format!("images/{base}"), false));
            if let Some(parent) = parent {
                candidates.push((parent, format!("images/{base}"), false));
            }
        }
    }
    let mut refusal = None;
    for (d, n, written) in candidates {
        match side.check(d, &n) {
            Ok(p) => return Ok(p),
            Err(e @ SideError::Refused { .. }) if written && refusal.is_none() => refusal = Some(e),
            Err(_) => {}
        }
    }
    Err(refusal.unwrap_or_else(|| SideError::NotFound(dir.join(name))))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png_bytes(w: u32, h: u32, color: png::ColorType, data: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, w, h);
            enc.set_color(color);
            enc.set_depth(png::BitDepth::Eight);
            let mut wr = enc.write_header().unwrap();
            wr.write_image_data(data).unwrap();
        }
        out
    }

    #[test]
    fn decodes_rgba_and_grey_png_to_rgb() {
        let rgba = png_bytes(2, 1, png::ColorType::Rgba, &[1, 2, 3, 255, 4, 5, 6, 0]);
        let t = decode(&rgba).unwrap();
        assert_eq!((t.width, t.height), (2, 1));
        assert_eq!(t.rgb, vec![1, 2, 3, 4, 5, 6]);
        let grey = png_bytes(1, 2, png::ColorType::Grayscale, &[7, 9]);
        let t = decode(&grey).unwrap();
        assert_eq!(t.rgb, vec![7, 7, 7, 9, 9, 9]);
    }

    /// An SGI header: storage, dimension, width, height, channels.
    fn sgi_header(storage: u8, dim: u16, w: u16, h: u16, z: u16) -> Vec<u8> {
        let mut b = vec![0u8; 512];
        b[..2].copy_from_slice(&SGI_MAGIC);
        b[2] = storage;
        b[3] = 1;
        b[4..6].copy_from_slice(&dim.to_be_bytes());
        b[6..8].copy_from_slice(&w.to_be_bytes());
        b[8..10].copy_from_slice(&h.to_be_bytes());
        b[10..12].copy_from_slice(&z.to_be_bytes());
        b
    }

    #[test]
    fn sgi_verbatim_and_run_length_images_decode_top_row_first() {
        // 2×2 RGB, verbatim: planes R, G, B, each bottom row first.
        let mut v = sgi_header(0, 3, 2, 2, 3);
        v.extend_from_slice(&[1, 2, 3, 4]); // R: bottom (1, 2), top (3, 4)
        v.extend_from_slice(&[10, 20, 30, 40]);
        v.extend_from_slice(&[100, 110, 120, 130]);
        let t = decode(&v).unwrap();
        assert_eq!((t.width, t.height), (2, 2));
        assert_eq!(t.rgb, vec![3, 30, 120, 4, 40, 130, 1, 10, 100, 2, 20, 110]);
        // 3×1 grey and alpha, run-length encoded: grey row "7 7 9" as a
        // repeat run of two and a literal run of one; alpha row "255 × 3".
        let mut r = sgi_header(1, 3, 3, 1, 2);
        let rows: [&[u8]; 2] = [&[0x02, 7, 0x81, 9, 0], &[0x03, 255, 0]];
        let table = 512 + 4 * 4;
        let mut offs = Vec::new();
        let mut data = Vec::new();
        for row in rows {
            offs.push((table + data.len()) as u32);
            data.extend_from_slice(row);
        }
        for o in &offs {
            r.extend_from_slice(&o.to_be_bytes());
        }
        for row in rows {
            r.extend_from_slice(&(row.len() as u32).to_be_bytes());
        }
        r.extend_from_slice(&data);
        let t = decode(&r).unwrap();
        assert_eq!(t.rgb, vec![7, 7, 7, 7, 7, 7, 9, 9, 9]);
        // Broken tables and runs are errors that say where, never panics.
        let mut bad = r.clone();
        bad[512..516].copy_from_slice(&u32::MAX.to_be_bytes());
        assert!(decode(&bad).unwrap_err().contains("row 0"));
        let mut long = r.clone();
        long[table] = 0x05; // a repeat run of 5 in a row of 3
        assert!(decode(&long).unwrap_err().contains("past the end"));
        let mut short = r.clone();
        short[table + 2] = 0; // "7 7" then the end: 2 of 3 pixels
        assert!(decode(&short).unwrap_err().contains("2 of 3"));
        assert!(decode(&v[..520]).unwrap_err().contains("needs 524"));
        assert!(decode(&v[..100]).unwrap_err().contains("header"));
        let mut deep = v.clone();
        deep[3] = 2;
        assert!(decode(&deep).unwrap_err().contains("2 bytes"));
        let huge = sgi_header(0, 3, 65535, 65535, 3);
        assert!(decode_limited(&huge, 1000)
            .unwrap_err()
            .contains("over the limit"));
        let mut odd = sgi_header(0, 3, 2, 2, 5);
        odd.extend_from_slice(&[0; 20]);
        assert!(decode(&odd).unwrap_err().contains("5 channels"));
        // Any byte of either file changed, or the file cut anywhere: an
        // image or an error, never a panic.
        let mut rng = crate::rng::Rng::new(11);
        for file in [&v, &r] {
            for _ in 0..2000 {
                let mut m = file.clone();
                let i = rng.below(m.len() as u64) as usize;
                m[i] = rng.next_u64() as u8;
                let cut = rng.below(m.len() as u64 + 1) as usize;
                let _ = decode(&m);
                let _ = decode(&m[..cut]);
            }
        }
    }

    #[test]
    fn garbage_and_truncated_images_are_errors() {
        assert!(decode(b"hello").is_err());
        let rgba = png_bytes(8, 8, png::ColorType::Rgb, &[5; 192]);
        assert!(decode(&rgba[..rgba.len() / 2]).is_err());
        assert!(decode(&[0xFF, 0xD8, 0xFF, 0x00]).is_err());
    }
}
