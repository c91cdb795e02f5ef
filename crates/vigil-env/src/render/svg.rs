//! SVG canvas, written by hand: one element per primitive.

use super::{Canvas, Color};
use std::fmt::Write;

/// An SVG document being drawn; [`finish`](Svg::finish) gives its text.
#[derive(Clone, Debug)]
pub struct Svg {
    width: usize,
    height: usize,
    body: String,
}

impl Svg {
    /// An empty `width × height` picture.
    pub fn new(width: usize, height: usize) -> Svg {
        Svg { width, height, body: String::new() }
    }

    /// The whole document, XML declaration included.
    pub fn finish(self) -> String {
        format!(
            "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\">\n{}</svg>\n",
            self.body,
            w = self.width,
            h = self.height
        )
    }
}

/// Text for an XML element: markup escaped, and control characters (which XML 1.0 forbids
/// even escaped) written as `\n`, `\u{1b}`.
fn esc(s: &str) -> String {
    vigil_nn::text::printable(s).replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

impl Canvas for Svg {
    fn rect(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, c: Color) {
        let _ = writeln!(
            self.body,
            "<rect x=\"{x0:.2}\" y=\"{y0:.2}\" width=\"{:.2}\" height=\"{:.2}\" fill=\"{}\"/>",
            x1 - x0,
            y1 - y0,
            c.hex()
        );
    }

    fn disk(&mut self, cx: f64, cy: f64, r: f64, c: Color) {
        let _ = writeln!(
            self.body,
            "<circle cx=\"{cx:.2}\" cy=\"{cy:.2}\" r=\"{r:.2}\" fill=\"{}\"/>",
            c.hex()
        );
    }

    fn ring(&mut self, cx: f64, cy: f64, r: f64, width: f64, c: Color) {
        let _ = writeln!(
            self.body,
            "<circle cx=\"{cx:.2}\" cy=\"{cy:.2}\" r=\"{r:.2}\" fill=\"none\" stroke=\"{}\" stroke-width=\"{width:.2}\"/>",
            c.hex()
        );
    }

    fn line(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, width: f64, c: Color) {
        let _ = writeln!(
            self.body,
            "<line x1=\"{x0:.2}\" y1=\"{y0:.2}\" x2=\"{x1:.2}\" y2=\"{y1:.2}\" stroke=\"{}\" stroke-width=\"{width:.2}\" stroke-linecap=\"round\"/>",
            c.hex()
        );
    }

    fn text(&mut self, x: f64, y: f64, size: f64, s: &str) {
        let _ = writeln!(
            self.body,
            "<text x=\"{x:.1}\" y=\"{y:.1}\" font-family=\"sans-serif\" font-size=\"{size:.1}\" fill=\"{}\">{}</text>",
            Color::Floor.hex(),
            esc(s)
        );
    }
}
