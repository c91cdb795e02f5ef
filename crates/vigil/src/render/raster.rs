//! Indexed-colour raster canvas, written as PNG or animated GIF.

use super::draw::{Canvas, Color, PALETTE};
use anyhow::{Context, Result};
use std::borrow::Cow;
use std::io::{BufWriter, Write};

/// One byte per pixel: an index into [`PALETTE`].
#[derive(Clone)]
pub struct Raster {
    pub width: usize,
    pub height: usize,
    pub pixels: Vec<u8>,
}

impl Raster {
    /// Fills the pixels whose centres lie between radii `ri` and `ro` of `(cx, cy)` (a disk
    /// when `ri` is 0).
    fn annulus(&mut self, cx: f64, cy: f64, ri: f64, ro: f64, c: Color) {
        let (xa, xb) = self.span(cx - ro - 1.0, cx + ro + 1.0, self.width);
        let (ya, yb) = self.span(cy - ro - 1.0, cy + ro + 1.0, self.height);
        for y in ya..yb {
            let dy = y as f64 + 0.5 - cy;
            for x in xa..xb {
                let dx = x as f64 + 0.5 - cx;
                let d2 = dx * dx + dy * dy;
                if d2 <= ro * ro && d2 >= ri * ri {
                    self.pixels[y * self.width + x] = c as u8;
                }
            }
        }
    }

    pub fn new(width: usize, height: usize) -> Raster {
        Raster { width, height, pixels: vec![Color::Margin as u8; width * height] }
    }

    #[inline]
    fn span(&self, lo: f64, hi: f64, n: usize) -> (usize, usize) {
        (lo.max(0.0).floor() as usize, (hi.ceil().max(0.0) as usize).min(n))
    }
}

/// Palette index no drawing uses: the transparent colour of GIF difference frames.
const TRANSPARENT: u8 = PALETTE.len() as u8;

fn palette_bytes() -> Vec<u8> {
    let mut p: Vec<u8> = PALETTE.iter().flat_map(|&(r, g, b)| [r, g, b]).collect();
    p.extend_from_slice(&[255, 0, 255]); // TRANSPARENT
    p
}

impl Canvas for Raster {
    fn rect(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, c: Color) {
        // Pixels whose centre lies inside: x + 0.5 in [x0, x1).
        let first = |lo: f64, n: usize| ((lo - 0.5).ceil().max(0.0) as usize).min(n);
        let (xa, xb) = (first(x0, self.width), first(x1, self.width));
        let (ya, yb) = (first(y0, self.height), first(y1, self.height));
        for y in ya..yb {
            self.pixels[y * self.width + xa..y * self.width + xb.max(xa)].fill(c as u8);
        }
    }

    fn disk(&mut self, cx: f64, cy: f64, r: f64, c: Color) {
        self.annulus(cx, cy, 0.0, r.max(0.5), c);
    }

    fn ring(&mut self, cx: f64, cy: f64, r: f64, width: f64, c: Color) {
        self.annulus(cx, cy, (r - width / 2.0).max(0.0), r + width / 2.0, c);
    }

    fn line(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, width: f64, c: Color) {
        // Stamps along the segment every half pixel.
        let len = ((x1 - x0).powi(2) + (y1 - y0).powi(2)).sqrt();
        let n = (len * 2.0).ceil() as usize + 1;
        let thin = width <= 1.25;
        for i in 0..=n {
            let t = i as f64 / n as f64;
            let (x, y) = (x0 + t * (x1 - x0), y0 + t * (y1 - y0));
            if thin {
                if x >= 0.0 && y >= 0.0 && (x as usize) < self.width && (y as usize) < self.height {
                    self.pixels[y as usize * self.width + x as usize] = c as u8;
                }
            } else {
                self.disk(x, y, width / 2.0, c);
            }
        }
    }
}

/// One raster as an indexed-colour PNG, in memory (written at once by the caller).
pub fn png_bytes(img: &Raster) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, img.width as u32, img.height as u32);
    enc.set_color(png::ColorType::Indexed);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_palette(palette_bytes());
    let mut writer = enc.write_header().context("encoding the PNG")?;
    writer.write_image_data(&img.pixels).context("encoding the PNG")?;
    writer.finish().context("encoding the PNG")?;
    Ok(out)
}

/// Streams frames to `out` as a looping GIF; each frame after the first stores only the
/// rectangle that changed, which keeps long episodes small. Frames are drawn one at a time, so
/// memory holds two frames whatever the episode's length.
pub fn write_gif(
    out: &mut dyn Write,
    frames: impl Iterator<Item = Raster>,
    delay_cs: u16,
) -> std::io::Result<()> {
    let gif_error = |e: gif::EncodingError| match e {
        gif::EncodingError::Io(e) => e,
        e => std::io::Error::other(e),
    };
    let mut frames = frames.peekable();
    let Some(first) = frames.peek() else {
        return Err(std::io::Error::other("no frames to write"));
    };
    let (w, h) = (first.width, first.height);
    if w > u16::MAX as usize || h > u16::MAX as usize {
        return Err(std::io::Error::other("image too large for GIF"));
    }
    let mut enc = gif::Encoder::new(BufWriter::new(out), w as u16, h as u16, &palette_bytes())
        .map_err(gif_error)?;
    enc.set_repeat(gif::Repeat::Infinite).map_err(gif_error)?;
    let mut prev: Option<Raster> = None;
    let mut patch = Vec::new();
    for img in frames {
        let (x0, y0, x1, y1) = match &prev {
            None => (0, 0, w, h),
            Some(p) => changed_rect(p, &img).unwrap_or((0, 0, 1, 1)),
        };
        patch.clear();
        for y in y0..y1 {
            let row = &img.pixels[y * w + x0..y * w + x1];
            match &prev {
                // Unchanged pixels become transparent: long runs that LZW packs tightly.
                Some(p) => {
                    let old = &p.pixels[y * w + x0..y * w + x1];
                    patch.extend(
                        row.iter().zip(old).map(|(n, o)| if n == o { TRANSPARENT } else { *n }),
                    );
                }
                None => patch.extend_from_slice(row),
            }
        }
        let frame = gif::Frame {
            delay: delay_cs,
            left: x0 as u16,
            top: y0 as u16,
            width: (x1 - x0) as u16,
            height: (y1 - y0) as u16,
            buffer: Cow::Borrowed(&patch),
            transparent: prev.as_ref().map(|_| TRANSPARENT),
            ..gif::Frame::default()
        };
        enc.write_frame(&frame).map_err(gif_error)?;
        prev = Some(img);
    }
    // The trailer, then the buffer: an error in either is an error of the whole file.
    let mut out = enc.into_inner().map_err(gif_error)?;
    out.flush()
}

/// Bounding box `[x0, x1) × [y0, y1)` of the pixels that differ, `None` if none do.
fn changed_rect(a: &Raster, b: &Raster) -> Option<(usize, usize, usize, usize)> {
    let w = a.width;
    let rows: Vec<usize> = (0..a.height)
        .filter(|&y| a.pixels[y * w..(y + 1) * w] != b.pixels[y * w..(y + 1) * w])
        .collect();
    let (&y0, &y1) = (rows.first()?, rows.last()?);
    let (mut x0, mut x1) = (w, 0);
    for y in y0..=y1 {
        let (ra, rb) = (&a.pixels[y * w..(y + 1) * w], &b.pixels[y * w..(y + 1) * w]);
        if let Some(f) = (0..w).find(|&x| ra[x] != rb[x]) {
            x0 = x0.min(f);
            x1 = x1.max((0..w).rev().find(|&x| ra[x] != rb[x]).unwrap_or(f) + 1);
        }
    }
    Some((x0, y0, x1, y1 + 1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_cover_the_expected_pixels() {
        let mut r = Raster::new(20, 10);
        r.rect(2.0, 2.0, 5.0, 4.0, Color::Floor);
        let floor = r.pixels.iter().filter(|&&p| p == Color::Floor as u8).count();
        assert_eq!(floor, 3 * 2);
        r.disk(10.0, 5.0, 3.0, Color::Goal);
        let goal = r.pixels.iter().filter(|&&p| p == Color::Goal as u8).count();
        assert!((24..=32).contains(&goal), "≈ π·9 pixels, got {goal}");
        r.line(0.0, 9.5, 19.9, 9.5, 1.0, Color::Ray);
        assert!(r.pixels[9 * 20..].iter().all(|&p| p == Color::Ray as u8));
        let mut s = r.clone();
        assert_eq!(changed_rect(&r, &s), None);
        s.pixels[3 * 20 + 7] = Color::Hit as u8;
        assert_eq!(changed_rect(&r, &s), Some((7, 3, 8, 4)));
    }
}
