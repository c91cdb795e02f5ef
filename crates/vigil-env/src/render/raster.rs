//! RGB raster canvas: what Gymnasium's `render_mode="rgb_array"` returns and what the PNG and
//! GIF encoders write.

use super::{Canvas, Color};

/// An RGB image: `height × width × 3` bytes, row-major, top row first.
///
/// Pixels are set only through [`Canvas`], so every pixel is one of the [`PALETTE`](super::PALETTE)
/// colours — which lets the encoders write indexed-colour files.
#[derive(Clone, PartialEq, Eq)]
pub struct Raster {
    width: usize,
    height: usize,
    pixels: Vec<[u8; 3]>,
}

impl std::fmt::Debug for Raster {
    // The pixels would be pages of numbers.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Raster({} × {})", self.width, self.height)
    }
}

impl Raster {
    /// A `width × height` image filled with the margin colour.
    pub fn new(width: usize, height: usize) -> Raster {
        let mut pixels = vec![[0; 3]; width * height];
        fill(&mut pixels, Color::Margin.rgb());
        Raster { width, height, pixels }
    }

    /// Width in pixels.
    #[inline]
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    #[inline]
    pub fn height(&self) -> usize {
        self.height
    }

    /// `[height, width, 3]`: the shape of [`as_bytes`](Raster::as_bytes) as an array (numpy's
    /// order).
    #[inline]
    pub fn shape(&self) -> [usize; 3] {
        [self.height, self.width, 3]
    }

    /// The pixels: `height × width × 3` bytes, row-major, red, green, blue.
    #[inline]
    pub fn as_bytes(&self) -> &[u8] {
        self.pixels.as_flattened()
    }

    /// The pixels as [`as_bytes`](Raster::as_bytes) orders them, without a copy.
    pub fn into_bytes(self) -> Vec<u8> {
        self.pixels.into_flattened()
    }

    /// The RGB of the pixel in column `x`, row `y` (`None` outside the image).
    #[inline]
    pub fn pixel(&self, x: usize, y: usize) -> Option<[u8; 3]> {
        (x < self.width && y < self.height).then(|| self.pixels[y * self.width + x])
    }

    /// The pixels, one `[r, g, b]` each, row-major (the encoders compare and index them).
    #[cfg(feature = "encode")]
    #[inline]
    pub(super) fn pixels(&self) -> &[[u8; 3]] {
        &self.pixels
    }

    /// Fills the pixels whose centres lie between radii `ri` and `ro` of `(cx, cy)` (a disk
    /// when `ri` is 0).
    fn annulus(&mut self, cx: f64, cy: f64, ri: f64, ro: f64, c: Color) {
        let c = c.rgb();
        let (xa, xb) = self.span(cx - ro - 1.0, cx + ro + 1.0, self.width);
        let (ya, yb) = self.span(cy - ro - 1.0, cy + ro + 1.0, self.height);
        for y in ya..yb {
            let dy = y as f64 + 0.5 - cy;
            for x in xa..xb {
                let dx = x as f64 + 0.5 - cx;
                let d2 = dx * dx + dy * dy;
                if d2 <= ro * ro && d2 >= ri * ri {
                    self.pixels[y * self.width + x] = c;
                }
            }
        }
    }

    #[inline]
    fn span(&self, lo: f64, hi: f64, n: usize) -> (usize, usize) {
        (lo.max(0.0).floor() as usize, (hi.ceil().max(0.0) as usize).min(n))
    }
}

/// Sets every pixel of `px` to `c` by doubling copies: `slice::fill` goes pixel by pixel for
/// 3-byte pixels, several times slower than memcpy on the large rectangles of every frame.
fn fill(px: &mut [[u8; 3]], c: [u8; 3]) {
    let Some(first) = px.first_mut() else { return };
    *first = c;
    let mut done = 1;
    while done < px.len() {
        let n = done.min(px.len() - done);
        px.copy_within(..n, done);
        done += n;
    }
}

impl Canvas for Raster {
    fn rect(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, c: Color) {
        // Pixels whose centre lies inside: x + 0.5 in [x0, x1).
        let first = |lo: f64, n: usize| ((lo - 0.5).ceil().max(0.0) as usize).min(n);
        let (xa, xb) = (first(x0, self.width), first(x1, self.width));
        let (ya, yb) = (first(y0, self.height), first(y1, self.height));
        if ya >= yb || xa >= xb {
            return;
        }
        // One row filled, then copied into the others.
        let row = ya * self.width + xa..ya * self.width + xb;
        fill(&mut self.pixels[row.clone()], c.rgb());
        for y in ya + 1..yb {
            self.pixels.copy_within(row.clone(), y * self.width + xa);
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
                    self.pixels[y as usize * self.width + x as usize] = c.rgb();
                }
            } else {
                self.disk(x, y, width / 2.0, c);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count(r: &Raster, c: Color) -> usize {
        r.as_bytes().chunks_exact(3).filter(|&p| p == c.rgb()).count()
    }

    #[test]
    fn primitives_cover_the_expected_pixels() {
        let mut r = Raster::new(20, 10);
        r.rect(2.0, 2.0, 5.0, 4.0, Color::Floor);
        assert_eq!(count(&r, Color::Floor), 3 * 2);
        r.disk(10.0, 5.0, 3.0, Color::Goal);
        let goal = count(&r, Color::Goal);
        assert!((24..=32).contains(&goal), "≈ π·9 pixels, got {goal}");
        r.line(0.0, 9.5, 19.9, 9.5, 1.0, Color::Ray);
        assert!((0..20).all(|x| r.pixel(x, 9) == Some(Color::Ray.rgb())));
    }

    #[test]
    fn bytes_are_rows_of_rgb() {
        let mut r = Raster::new(3, 2);
        r.rect(1.0, 1.0, 2.0, 2.0, Color::Goal);
        assert_eq!(r.shape(), [2, 3, 3]);
        assert_eq!(r.as_bytes().len(), 2 * 3 * 3);
        assert_eq!(r.pixel(1, 1), Some(Color::Goal.rgb()));
        assert_eq!(r.pixel(3, 0), None);
        assert_eq!(&r.as_bytes()[(3 + 1) * 3..(3 + 2) * 3], &Color::Goal.rgb());
        assert_eq!(&r.as_bytes()[..3], &Color::Margin.rgb());
        assert_eq!(r.clone().into_bytes(), r.as_bytes());
    }
}
