//! Photos as users have them: JPEG with EXIF orientation, PNG with alpha
//! and 16-bit channels, and files that are not photos at all.

use std::path::Path;
use std::time::Duration;
use viewdex::render::image_io::{exif_orientation, orient, read_photo, PHOTO_MATTE};

fn data() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data"))
}

type Writers = (fn(u16) -> [u8; 2], fn(u32) -> [u8; 4]);

/// An APP1 Exif segment holding IFD0 with one tag: orientation `o`.
fn exif_app1(o: u16, big_endian: bool) -> Vec<u8> {
    let (w16, w32): Writers = if big_endian {
        (u16::to_be_bytes, u32::to_be_bytes)
    } else {
        (u16::to_le_bytes, u32::to_le_bytes)
    };
    let mut tiff = Vec::new();
    tiff.extend_from_slice(if big_endian { b"MM" } else { b"II" });
    tiff.extend_from_slice(&w16(42));
    tiff.extend_from_slice(&w32(8));
    tiff.extend_from_slice(&w16(1)); // one entry
    tiff.extend_from_slice(&w16(0x0112));
    tiff.extend_from_slice(&w16(3)); // SHORT
    tiff.extend_from_slice(&w32(1));
    tiff.extend_from_slice(&w16(o));
    tiff.extend_from_slice(&[0, 0]);
    tiff.extend_from_slice(&w32(0)); // no next IFD
    let mut seg = b"Exif\0\0".to_vec();
    seg.extend_from_slice(&tiff);
    let mut out = vec![0xFF, 0xE1];
    out.extend_from_slice(&((seg.len() + 2) as u16).to_be_bytes());
    out.extend_from_slice(&seg);
    out
}

fn with_exif(jpeg: &[u8], o: u16, big_endian: bool) -> Vec<u8> {
    let mut out = jpeg[..2].to_vec();
    out.extend_from_slice(&exif_app1(o, big_endian));
    out.extend_from_slice(&jpeg[2..]);
    out
}

#[test]
fn exif_orientation_is_applied_to_jpeg_photos() {
    let tmp = tempfile::tempdir().unwrap();
    let src = std::fs::read(data().join("crop-000005.jpg")).unwrap();
    let upright = read_photo(&data().join("crop-000005.jpg")).unwrap();
    assert_eq!(exif_orientation(&src), 1);
    for (o, be) in [(6u16, false), (8, true), (3, false), (5, true)] {
        let bytes = with_exif(&src, o, be);
        assert_eq!(exif_orientation(&bytes), o as u8);
        let p = tmp.path().join(format!("o{o}.jpg"));
        std::fs::write(&p, &bytes).unwrap();
        let img = read_photo(&p).unwrap();
        let want = orient(upright.clone(), o as u8);
        if o >= 5 {
            assert_eq!((img.width, img.height), (upright.height, upright.width));
        }
        assert_eq!((img.width, img.height), (want.width, want.height));
        assert!(img.data == want.data, "orientation {o}");
    }
    // Orientation 6 is a quarter turn clockwise: the stored top-left pixel
    // is shown top-right.
    let p = tmp.path().join("o6.jpg");
    let img = read_photo(&p).unwrap();
    let w = img.width as usize;
    assert_eq!(&img.data[(w - 1) * 3..w * 3], &upright.data[..3]);
}

fn write_png(path: &Path, w: u32, h: u32, color: png::ColorType, depth: png::BitDepth, px: &[u8]) {
    let f = std::fs::File::create(path).unwrap();
    let mut e = png::Encoder::new(std::io::BufWriter::new(f), w, h);
    e.set_color(color);
    e.set_depth(depth);
    e.write_header().unwrap().write_image_data(px).unwrap();
}

#[test]
fn alpha_is_composited_over_the_matte_and_16_bit_is_read() {
    let tmp = tempfile::tempdir().unwrap();
    // 2×1 RGBA8: opaque red, fully transparent red.
    let p = tmp.path().join("a.png");
    write_png(
        &p,
        2,
        1,
        png::ColorType::Rgba,
        png::BitDepth::Eight,
        &[255, 0, 0, 255, 255, 0, 0, 0],
    );
    let img = read_photo(&p).unwrap();
    assert_eq!(&img.data[..3], &[255, 0, 0]);
    assert_eq!(&img.data[3..], &PHOTO_MATTE);
    // 1×1 grey+alpha 16-bit, half transparent white: half-way to the matte.
    let p = tmp.path().join("g16.png");
    write_png(
        &p,
        1,
        1,
        png::ColorType::GrayscaleAlpha,
        png::BitDepth::Sixteen,
        &[0xFF, 0xFF, 0x80, 0x00],
    );
    let img = read_photo(&p).unwrap();
    let want = ((255u32 * 128 + 128 * 127 + 127) / 255) as u8;
    assert_eq!(img.data, vec![want; 3]);
}

#[test]
fn a_fifo_or_a_lying_header_is_refused_without_hanging_or_allocating() {
    let tmp = tempfile::tempdir().unwrap();
    let fifo = tmp.path().join("pipe.jpg");
    assert!(std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let (tx, rx) = std::sync::mpsc::channel();
    let f2 = fifo.clone();
    std::thread::spawn(move || tx.send(read_photo(&f2).map(|_| ())).unwrap());
    let r = rx
        .recv_timeout(Duration::from_secs(20))
        .expect("reading a FIFO as a photo hung");
    let e = r.unwrap_err().to_string();
    assert!(e.contains("pipe.jpg") && e.contains("regular file"), "{e}");

    // A 1 000 000 × 1 000 000 PNG header over a few bytes of data.
    let p = tmp.path().join("huge.png");
    let mut b = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = b"IHDR".to_vec();
    ihdr.extend_from_slice(&1_000_000u32.to_be_bytes());
    ihdr.extend_from_slice(&1_000_000u32.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    b.extend_from_slice(&13u32.to_be_bytes());
    b.extend_from_slice(&ihdr);
    b.extend_from_slice(&crc32fast::hash(&ihdr).to_be_bytes());
    let idat = b"IDAT\x78\x9c";
    b.extend_from_slice(&2u32.to_be_bytes());
    b.extend_from_slice(idat);
    b.extend_from_slice(&crc32fast::hash(idat).to_be_bytes());
    b.extend_from_slice(&[0, 0, 0, 0, b'I', b'E', b'N', b'D', 0xAE, 0x42, 0x60, 0x82]);
    std::fs::write(&p, &b).unwrap();
    let e = read_photo(&p).unwrap_err().to_string();
    assert!(e.contains("huge.png") && e.contains("limit"), "{e}");
}

/// Found by the `photo` fuzz target (a timeout): 622 bytes of JPEG whose
/// frame header claims 4160 × 16639 pixels made the decoder fill 69 million
/// pixels, seconds of CPU. Refused from the header now, before decoding.
#[test]
fn a_tiny_jpeg_claiming_a_huge_frame_is_refused_before_decoding() {
    let p = Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/fuzz/regressions/photo/timeout-9d7497d83eb6d7c4b0a0996918235e21e67cfa3a"
    ));
    let e = read_photo(p).unwrap_err().to_string();
    assert!(
        e.contains("4160x16639") && e.contains("truncated or crafted"),
        "{e}"
    );
    // Real photos still decode.
    assert!(read_photo(&data().join("crop-000005.jpg")).is_ok());
}
