//! The report's figures: curves of mean ± standard deviation over seeds, one colour per
//! algorithm, drawn by plotters as PNG and SVG. The PNG's text uses the DejaVu Sans font
//! compiled into the binary, so nothing depends on the machine's fonts.

use anyhow::{anyhow, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

/// One curve: a label, and per step the mean and standard deviation over seeds.
pub struct Series {
    pub label: String,
    pub colour: RGBColor,
    /// (step, mean, std), by step.
    pub points: Vec<(f64, f64, f64)>,
}

/// One panel of a figure.
pub struct Panel {
    pub title: String,
    pub y_label: String,
    pub series: Vec<Series>,
}

/// A colour per algorithm, the same in every figure (Okabe–Ito, for colour-blind readers).
pub fn colour(index: usize) -> RGBColor {
    const PALETTE: [RGBColor; 9] = [
        RGBColor(0, 114, 178),
        RGBColor(230, 159, 0),
        RGBColor(0, 158, 115),
        RGBColor(204, 121, 167),
        RGBColor(86, 180, 233),
        RGBColor(213, 94, 0),
        RGBColor(120, 120, 120),
        RGBColor(0, 0, 0),
        RGBColor(240, 228, 66),
    ];
    PALETTE[index % PALETTE.len()]
}

/// 1.5M, 250k, 800: steps as a reader counts them.
fn steps_label(x: f64) -> String {
    if x >= 1e6 {
        format!("{}M", (x / 1e5).round() / 10.0)
    } else if x >= 1e3 {
        format!("{}k", (x / 1e2).round() / 10.0)
    } else {
        format!("{x:.0}")
    }
}

const FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The font is compiled in and known to parse; failing here would be a build defect.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// Draws `panels` side by side into `<stem>.png` and `<stem>.svg` in `dir`.
pub fn figure(dir: &Path, stem: &str, panels: &[Panel]) -> Result<()> {
    register_font();
    let size = (420 * panels.len().max(1) as u32, 360);
    let png = dir.join(format!("{stem}.png"));
    let svg = dir.join(format!("{stem}.svg"));
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        draw(&root, panels)?;
        root.present().map_err(|e| anyhow!("{}: {e}", png.display()))?;
    }
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        draw(&root, panels)?;
        root.present().map_err(|e| anyhow!("{}: {e}", svg.display()))?;
    }
    Ok(())
}

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, panels: &[Panel]) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let fail = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing a figure: {e:?}");
    root.fill(&WHITE).map_err(fail)?;
    let areas = root.split_evenly((1, panels.len().max(1)));
    for (area, panel) in areas.iter().zip(panels) {
        let points = panel.series.iter().flat_map(|s| s.points.iter());
        let finite: Vec<&(f64, f64, f64)> =
            points.filter(|p| p.0.is_finite() && p.1.is_finite()).collect();
        let x_max = finite.iter().map(|p| p.0).fold(1.0, f64::max);
        let y_min = finite.iter().map(|p| p.1 - p.2.max(0.0)).fold(0.0, f64::min);
        let mut y_max = finite.iter().map(|p| p.1 + p.2.max(0.0)).fold(f64::MIN, f64::max);
        if y_max.partial_cmp(&y_min) != Some(std::cmp::Ordering::Greater) {
            y_max = y_min + 1.0; // no finite point yet, or a flat curve
        }
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(0.0..x_max, y_min..y_max * 1.05)
            .map_err(fail)?;
        chart
            .configure_mesh()
            .x_desc("environment steps")
            .y_desc(&panel.y_label)
            .x_labels(5)
            .x_label_formatter(&|x| steps_label(*x))
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(fail)?;
        for s in &panel.series {
            let pts: Vec<&(f64, f64, f64)> =
                s.points.iter().filter(|p| p.1.is_finite() && p.2.is_finite()).collect();
            if pts.is_empty() {
                continue;
            }
            let band: Vec<(f64, f64)> = pts
                .iter()
                .map(|p| (p.0, p.1 + p.2))
                .chain(pts.iter().rev().map(|p| (p.0, p.1 - p.2)))
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(band, s.colour.mix(0.18).filled())))
                .map_err(fail)?;
            let colour = s.colour;
            chart
                .draw_series(LineSeries::new(
                    pts.iter().map(|p| (p.0, p.1)),
                    colour.stroke_width(2),
                ))
                .map_err(fail)?
                .label(s.label.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font(("sans-serif", 11))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .draw()
            .map_err(fail)?;
    }
    Ok(())
}
