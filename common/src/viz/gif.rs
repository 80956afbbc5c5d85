//! Animated GIFs of picture sequences (the episode viewer's movie).

use super::VizError;
use image::codecs::gif::{GifEncoder, Repeat};
use image::{Delay, Frame, RgbImage, RgbaImage, imageops};
use std::path::Path;

/// Write `frames` as a looping animated GIF, `delay_ms` per frame. Frames of other sizes than
/// the first are placed on a canvas of the first one's size (top-left).
pub fn save_gif(frames: &[RgbImage], delay_ms: u32, path: &Path) -> Result<(), VizError> {
    let write_err = |source: image::ImageError| VizError::Write {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::create(path).map_err(|e| write_err(image::ImageError::IoError(e)))?;
    let mut enc = GifEncoder::new_with_speed(std::io::BufWriter::new(file), 10);
    enc.set_repeat(Repeat::Infinite).map_err(write_err)?;
    let (w, h) = frames.first().map_or((1, 1), |f| f.dimensions());
    for f in frames {
        let mut canvas = RgbaImage::from_pixel(w, h, image::Rgba([0, 0, 0, 255]));
        let rgba = image::DynamicImage::ImageRgb8(f.clone()).to_rgba8();
        imageops::replace(&mut canvas, &rgba, 0, 0);
        let frame = Frame::from_parts(canvas, 0, 0, Delay::from_numer_denom_ms(delay_ms, 1));
        enc.encode_frame(frame).map_err(write_err)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{AnimationDecoder, Rgb, codecs::gif::GifDecoder};

    #[test]
    fn gif_has_one_frame_per_picture() {
        let dir = std::env::temp_dir().join(format!("sscnav-gif-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.gif");
        let frames = vec![
            RgbImage::from_pixel(8, 6, Rgb([255, 0, 0])),
            RgbImage::from_pixel(8, 6, Rgb([0, 0, 255])),
            RgbImage::from_pixel(4, 4, Rgb([0, 255, 0])),
        ];
        save_gif(&frames, 100, &path).unwrap();
        let dec =
            GifDecoder::new(std::io::BufReader::new(std::fs::File::open(&path).unwrap())).unwrap();
        let decoded: Vec<_> = dec.into_frames().collect::<Result<_, _>>().unwrap();
        assert_eq!(decoded.len(), 3);
        assert_eq!(decoded[0].buffer().dimensions(), (8, 6));
        let p = decoded[1].buffer().get_pixel(3, 3).0;
        assert!(p[2] > 200 && p[0] < 50, "{p:?}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
