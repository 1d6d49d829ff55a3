//! PNG encoding and decoding of RGB frames, deterministic for identical pixels.

use std::io::Cursor;

/// The image sides (pixels) phasebench accepts wherever a resolution is given: datagen's
/// `--resolution`, a fixture's, a pipeline dataset's, `--resize` of LeRobot frames.
pub const RESOLUTION_RANGE: std::ops::RangeInclusive<u32> = 16..=1024;

/// `RESOLUTION_RANGE` for a clap `value_parser!(u32).range(..)`.
pub const RESOLUTION_ARG_RANGE: std::ops::RangeInclusive<i64> =
    *RESOLUTION_RANGE.start() as i64..=*RESOLUTION_RANGE.end() as i64;

/// Encodes `[height, width, 3]` RGB pixels as PNG. Same pixels give the same bytes.
pub fn encode_png(rgb: &[u8], width: u32, height: u32) -> Result<Vec<u8>, String> {
    let expected = rgb_len(width, height);
    if rgb.len() != expected {
        return Err(format!(
            "{} bytes of pixels for a {width}x{height} RGB image (expected {expected})",
            rgb.len()
        ));
    }
    let mut out = Vec::with_capacity(expected / 2 + 128);
    let mut encoder = png::Encoder::new(&mut out, width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.set_compression(png::Compression::Fast);
    let mut writer = encoder.write_header().map_err(|e| e.to_string())?;
    writer.write_image_data(rgb).map_err(|e| e.to_string())?;
    writer.finish().map_err(|e| e.to_string())?;
    Ok(out)
}

/// Decodes a PNG into `out` (`[height, width, 3]` RGB), checking that it is exactly
/// `width`x`height` 8-bit RGB. RGBA, grey and palette images are refused: format v1 writes RGB.
pub fn decode_png_into(
    png_bytes: &[u8],
    width: u32,
    height: u32,
    out: &mut [u8],
) -> Result<(), String> {
    let decoder = png::Decoder::new(Cursor::new(png_bytes));
    let mut reader = decoder
        .read_info()
        .map_err(|e| format!("image does not decode as PNG: {e}"))?;
    let info = reader.info();
    if (info.width, info.height) != (width, height) {
        return Err(format!(
            "image is {}x{}, the dataset declares {width}x{height}",
            info.width, info.height
        ));
    }
    if info.color_type != png::ColorType::Rgb || info.bit_depth != png::BitDepth::Eight {
        return Err(format!(
            "image is {:?} at {:?} bits; format v1 stores 8-bit RGB",
            info.color_type, info.bit_depth
        ));
    }
    if out.len() != rgb_len(width, height) {
        return Err(format!(
            "output buffer of {} bytes for a {width}x{height} image",
            out.len()
        ));
    }
    reader
        .next_frame(out)
        .map_err(|e| format!("image does not decode as PNG: {e}"))?;
    Ok(())
}

/// Decodes a PNG into a new `[height, width, 3]` buffer.
pub fn decode_png(png_bytes: &[u8], width: u32, height: u32) -> Result<Vec<u8>, String> {
    let mut out = vec![0; rgb_len(width, height)];
    decode_png_into(png_bytes, width, height, &mut out)?;
    Ok(out)
}

/// Bytes of a `width`x`height` RGB image.
pub fn rgb_len(width: u32, height: u32) -> usize {
    width as usize * height as usize * 3
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_round_trip_and_size_check() {
        let (w, h) = (5, 3);
        let rgb: Vec<u8> = (0..rgb_len(w, h))
            .map(|i| u8::try_from(i * 7 % 256).unwrap())
            .collect();
        let png = encode_png(&rgb, w, h).unwrap();
        assert_eq!(
            encode_png(&rgb, w, h).unwrap(),
            png,
            "encoding is deterministic"
        );
        assert_eq!(decode_png(&png, w, h).unwrap(), rgb);
        let err = decode_png(&png, 3, 5).unwrap_err();
        assert!(err.contains("5x3") && err.contains("3x5"), "{err}");
        assert!(
            decode_png(b"not a png", w, h)
                .unwrap_err()
                .contains("does not decode")
        );
        assert!(encode_png(&rgb[1..], w, h).is_err());
    }
}
