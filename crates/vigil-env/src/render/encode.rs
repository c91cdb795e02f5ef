//! Indexed-colour PNG and streamed, animated GIF (the `encode` feature): every pixel of a
//! [`Raster`] is a palette colour, so one byte per pixel carries it.

use super::{Episode, Raster, View, PALETTE};
use std::borrow::Cow;
use std::io::{self, BufWriter, Write};

/// Palette index no drawing uses: the transparent colour of GIF difference frames.
const TRANSPARENT: u8 = PALETTE.len() as u8;

fn palette_bytes() -> Vec<u8> {
    let mut p: Vec<u8> = PALETTE.iter().flatten().copied().collect();
    p.extend_from_slice(&[255, 0, 255]); // TRANSPARENT
    p
}

/// Palette index by red value: the palette's reds all differ (checked when compiling), so
/// one table look-up finds a pixel's index.
const BY_RED: [u8; 256] = {
    let mut t = [u8::MAX; 256];
    let mut i = 0;
    while i < PALETTE.len() {
        assert!(t[PALETTE[i][0] as usize] == u8::MAX, "two palette colours share a red value");
        t[PALETTE[i][0] as usize] = i as u8;
        i += 1;
    }
    t
};

/// The palette index of a pixel's colour.
#[inline]
fn index(p: [u8; 3]) -> u8 {
    let i = BY_RED[p[0] as usize];
    if PALETTE.get(i as usize) == Some(&p) {
        i
    } else {
        // Not reached: pixels are set only through `Canvas`, that is to palette colours.
        0
    }
}

/// One raster as an indexed-colour PNG, in memory (so that the caller can write the file at
/// once, atomically).
///
/// # Errors
///
/// What the PNG encoder reports (an image wider or taller than PNG allows, or empty).
pub fn png_bytes(img: &Raster) -> io::Result<Vec<u8>> {
    let png_error = |e: png::EncodingError| match e {
        png::EncodingError::IoError(e) => e,
        e => io::Error::other(e),
    };
    let (w, h) = (u32::try_from(img.width()), u32::try_from(img.height()));
    let (Ok(w), Ok(h)) = (w, h) else {
        return Err(io::Error::other("image too large for PNG"));
    };
    let indices: Vec<u8> = img.pixels().iter().map(|&p| index(p)).collect();
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Indexed);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_palette(palette_bytes());
    let mut writer = enc.write_header().map_err(png_error)?;
    writer.write_image_data(&indices).map_err(png_error)?;
    writer.finish().map_err(png_error)?;
    Ok(out)
}

/// Streams frames to `out` as a looping GIF shown `delay_cs` hundredths of a second each;
/// each frame after the first stores only the rectangle that changed, which keeps long
/// episodes small. Frames are drawn one at a time, so memory holds two frames whatever the
/// episode's length. All frames must have the size of the first.
///
/// # Errors
///
/// No frames, frames of different sizes, an image larger than 65535 pixels a side, or what
/// writing to `out` reports.
pub fn write_gif(
    out: &mut dyn Write,
    frames: impl IntoIterator<Item = Raster>,
    delay_cs: u16,
) -> io::Result<()> {
    let gif_error = |e: gif::EncodingError| match e {
        gif::EncodingError::Io(e) => e,
        e => io::Error::other(e),
    };
    let mut frames = frames.into_iter().peekable();
    let Some(first) = frames.peek() else {
        return Err(io::Error::other("no frames to write"));
    };
    let (w, h) = (first.width(), first.height());
    if w > u16::MAX as usize || h > u16::MAX as usize {
        return Err(io::Error::other("image too large for GIF"));
    }
    let mut enc = gif::Encoder::new(BufWriter::new(out), w as u16, h as u16, &palette_bytes())
        .map_err(gif_error)?;
    enc.set_repeat(gif::Repeat::Infinite).map_err(gif_error)?;
    let mut prev: Option<Raster> = None;
    let mut patch = Vec::new();
    for img in frames {
        if (img.width(), img.height()) != (w, h) {
            return Err(io::Error::other(format!(
                "GIF frame of {} × {} pixels after frames of {w} × {h}",
                img.width(),
                img.height()
            )));
        }
        let (x0, y0, x1, y1) = match &prev {
            None => (0, 0, w, h),
            Some(p) => changed_rect(p, &img).unwrap_or((0, 0, 1, 1)),
        };
        patch.clear();
        for y in y0..y1 {
            let row = &img.pixels()[y * w + x0..y * w + x1];
            match &prev {
                // Unchanged pixels become transparent: long runs that LZW packs tightly.
                Some(p) => {
                    let old = &p.pixels()[y * w + x0..y * w + x1];
                    patch.extend(row.iter().zip(old).map(|(n, o)| {
                        if n == o {
                            TRANSPARENT
                        } else {
                            index(*n)
                        }
                    }));
                }
                None => patch.extend(row.iter().map(|&p| index(p))),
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

/// Streams the episode to `out` as a looping GIF ([`write_gif`]): every `every`-th frame
/// (0, `every`, 2·`every`, …) and always the last, each shown `delay_cs` hundredths of a
/// second.
///
/// # Errors
///
/// `every` = 0, or what [`write_gif`] reports.
pub fn write_episode_gif(
    out: &mut dyn Write,
    ep: &Episode,
    view: &View,
    every: usize,
    delay_cs: u16,
) -> io::Result<()> {
    if every == 0 {
        return Err(io::Error::new(io::ErrorKind::InvalidInput, "GIF: every must be at least 1"));
    }
    let last = ep.frames.len().saturating_sub(1);
    let mut indices: Vec<usize> = (0..ep.frames.len()).step_by(every).collect();
    if indices.last() != Some(&last) {
        indices.push(last);
    }
    write_gif(out, indices.into_iter().map(|i| ep.raster(view, i)), delay_cs)
}

/// Bounding box `[x0, x1) × [y0, y1)` of the pixels that differ, `None` if none do.
fn changed_rect(a: &Raster, b: &Raster) -> Option<(usize, usize, usize, usize)> {
    // Compared as bytes, which the compiler vectorises (3-byte pixels it compares one by one).
    let w = a.width() * 3;
    let (a, b) = (a.as_bytes(), b.as_bytes());
    let row = |y: usize| (&a[y * w..(y + 1) * w], &b[y * w..(y + 1) * w]);
    let rows: Vec<usize> = (0..a.len() / w.max(1))
        .filter(|&y| {
            let (ra, rb) = row(y);
            ra != rb
        })
        .collect();
    let (&y0, &y1) = (rows.first()?, rows.last()?);
    let (mut x0, mut x1) = (w, 0);
    for y in y0..=y1 {
        let (ra, rb) = row(y);
        if let Some(f) = first_diff(ra, rb) {
            x0 = x0.min(f);
            x1 = x1.max(last_diff(ra, rb).unwrap_or(f) + 1);
        }
    }
    // Bytes to pixels: the pixel of the first differing byte, through that of the last.
    Some((x0 / 3, y0, x1.div_ceil(3), y1 + 1))
}

/// Chunk length of the difference scans: equal chunks are skipped by one comparison each.
const CHUNK: usize = 48;

/// Index of the first byte where `a` and `b` (of equal length) differ.
fn first_diff(a: &[u8], b: &[u8]) -> Option<usize> {
    let at = a.chunks(CHUNK).zip(b.chunks(CHUNK)).position(|(p, q)| p != q)? * CHUNK;
    Some(at + a[at..].iter().zip(&b[at..]).position(|(p, q)| p != q)?)
}

/// Index of the last byte where `a` and `b` (of equal length) differ.
fn last_diff(a: &[u8], b: &[u8]) -> Option<usize> {
    let n = a.len();
    let back = a.rchunks(CHUNK).zip(b.rchunks(CHUNK)).position(|(p, q)| p != q)? * CHUNK;
    let end = n - back;
    a[..end].iter().zip(&b[..end]).rposition(|(p, q)| p != q)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::{Canvas, Color};

    #[test]
    fn changed_rect_bounds_the_difference() {
        let mut r = Raster::new(20, 10);
        r.disk(10.0, 5.0, 3.0, Color::Goal);
        let mut s = r.clone();
        assert_eq!(changed_rect(&r, &s), None);
        s.rect(7.0, 3.0, 8.0, 4.0, Color::Hit);
        assert_eq!(changed_rect(&r, &s), Some((7, 3, 8, 4)));
        // Rows longer than the scan's chunks, differences in several chunks and rows.
        let r = Raster::new(70, 6);
        let mut s = r.clone();
        s.rect(2.0, 1.0, 3.0, 2.0, Color::Floor);
        s.rect(61.0, 4.0, 62.0, 5.0, Color::Robot);
        s.rect(30.0, 2.0, 31.0, 3.0, Color::Wall);
        assert_eq!(changed_rect(&r, &s), Some((2, 1, 62, 5)));
        assert_eq!(changed_rect(&s, &r), Some((2, 1, 62, 5)));
    }

    #[test]
    fn png_decodes_to_the_raster() {
        let mut r = Raster::new(31, 17);
        r.rect(2.0, 2.0, 25.0, 15.0, Color::Floor);
        r.disk(10.0, 8.0, 4.0, Color::Goal);
        r.line(0.0, 0.0, 30.0, 16.0, 2.0, Color::TrajectoryCost);
        let bytes = png_bytes(&r).unwrap();
        let mut reader = png::Decoder::new(io::Cursor::new(bytes)).read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (31, 17));
        assert_eq!(info.color_type, png::ColorType::Indexed);
        let rgb: Vec<u8> =
            buf[..info.buffer_size()].iter().flat_map(|&i| PALETTE[i as usize]).collect();
        assert_eq!(rgb, r.as_bytes());
    }

    #[test]
    fn gif_refuses_no_frames_and_frames_of_another_size() {
        let mut out = Vec::new();
        assert!(write_gif(&mut out, Vec::new(), 5).is_err());
        let frames = vec![Raster::new(8, 8), Raster::new(9, 8)];
        let e = write_gif(&mut Vec::new(), frames, 5).unwrap_err();
        assert!(e.to_string().contains("9 × 8"), "{e}");
        write_gif(&mut out, vec![Raster::new(8, 8), Raster::new(8, 8)], 5).unwrap();
        assert!(out.starts_with(b"GIF89a") && out.ends_with(b";"));
    }
}
