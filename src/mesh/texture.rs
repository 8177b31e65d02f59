//! Decoding diffuse textures (PNG, JPEG) into RGB8, and finding texture
//! files whose paths were written on another machine.

use std::path::{Path, PathBuf};

use super::Texture;

/// Largest image decoded (pixels): JPEG headers are checked against it
/// before any pixel buffer is allocated.
pub const MAX_IMAGE_PIXELS: u64 = 100_000_000;

/// Decodes PNG or JPEG bytes (told apart by their magic bytes) into RGB8.
pub fn decode(bytes: &[u8]) -> Result<Texture, String> {
    if bytes.starts_with(&[0x89, b'P', b'N', b'G']) {
        decode_png(bytes)
    } else if bytes.starts_with(&[0xFF, 0xD8]) {
        decode_jpeg(bytes)
    } else {
        Err("not a PNG or JPEG image".into())
    }
}

fn decode_png(bytes: &[u8]) -> Result<Texture, String> {
    let mut dec = png::Decoder::new(std::io::Cursor::new(bytes));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = dec.read_info().map_err(|e| format!("PNG: {e}"))?;
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| format!("PNG: {e}"))?;
    let (w, h) = (info.width, info.height);
    let px = (w as usize) * (h as usize);
    let src = &buf[..info.buffer_size()];
    let channels = match info.color_type {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        png::ColorType::Indexed => return Err("PNG: palette not expanded".into()),
    };
    if info.bit_depth != png::BitDepth::Eight {
        return Err(format!("PNG: unexpected bit depth {:?}", info.bit_depth));
    }
    let rgb = to_rgb(src, px, channels, w as usize, info.line_size)?;
    Ok(Texture {
        width: w,
        height: h,
        rgb,
    })
}

/// Packs rows of `channels`-byte pixels (grey, grey+alpha, RGB, RGBA) into RGB.
fn to_rgb(
    src: &[u8],
    px: usize,
    channels: usize,
    width: usize,
    line: usize,
) -> Result<Vec<u8>, String> {
    let mut rgb = Vec::with_capacity(px * 3);
    if width == 0 {
        return Ok(rgb);
    }
    for row in src.chunks(line) {
        for p in row[..(width * channels).min(row.len())].chunks_exact(channels) {
            match channels {
                1 | 2 => rgb.extend_from_slice(&[p[0], p[0], p[0]]),
                _ => rgb.extend_from_slice(&p[..3]),
            }
        }
    }
    if rgb.len() != px * 3 {
        return Err("image data shorter than its size".into());
    }
    Ok(rgb)
}

/// Decodes a baseline or progressive JPEG (grey, RGB or CMYK) into RGB8,
/// refusing from its header one over [`MAX_IMAGE_PIXELS`] or empty.
pub fn decode_jpeg(bytes: &[u8]) -> Result<Texture, String> {
    let mut dec = jpeg_decoder::Decoder::new(std::io::Cursor::new(bytes));
    dec.read_info().map_err(|e| format!("JPEG: {e}"))?;
    let info = dec.info().ok_or("JPEG: no image info")?;
    let n = info.width as u64 * info.height as u64;
    if n == 0 || n > MAX_IMAGE_PIXELS {
        return Err(format!(
            "JPEG of {}x{} pixels: empty or over the limit of {MAX_IMAGE_PIXELS}",
            info.width, info.height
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
/// separators turned round, and by its bare file name (ShapeNet's MTLs
/// often carry absolute paths from the authoring machine, or options such
/// as `-s 1 1 1` before the name).
pub fn resolve(dir: &Path, name: &str) -> Result<PathBuf, PathBuf> {
    let name = name.trim();
    let direct = dir.join(name);
    let mut candidates = vec![direct.clone()];
    let slashed = name.replace('\\', "/");
    candidates.push(dir.join(&slashed));
    if let Some(last) = slashed.split_whitespace().last() {
        candidates.push(dir.join(last));
        if let Some(base) = Path::new(last).file_name() {
            candidates.push(dir.join(base));
            candidates.push(dir.join("images").join(base));
            if let Some(parent) = dir.parent() {
                candidates.push(parent.join("images").join(base));
            }
        }
    }
    candidates.into_iter().find(|p| p.is_file()).ok_or(direct)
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

    #[test]
    fn garbage_and_truncated_images_are_errors() {
        assert!(decode(b"hello").is_err());
        let rgba = png_bytes(8, 8, png::ColorType::Rgb, &[5; 192]);
        assert!(decode(&rgba[..rgba.len() / 2]).is_err());
        assert!(decode(&[0xFF, 0xD8, 0xFF, 0x00]).is_err());
    }
}
