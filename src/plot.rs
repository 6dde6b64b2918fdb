//! PNG plots in the style of the paper's figures (recall against window
//! length, error CDFs, top views), drawn with `plotters` and an embedded
//! font so that no system font is needed.

use crate::error::{Error, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

/// DejaVu Sans (Bitstream Vera licence, see `assets/DejaVuSans-LICENSE.txt`).
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

fn ensure_font() {
    static REGISTER: Once = Once::new();
    REGISTER.call_once(|| {
        // The font is a valid TTF built into the binary; a failure here
        // would be a packaging error caught by the plot tests.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// A named series of points.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend label.
    pub name: String,
    /// The points, in x order.
    pub points: Vec<(f64, f64)>,
}

/// Axis scale.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scale {
    /// Linear.
    Linear,
    /// Logarithmic (positive values only).
    Log,
}

/// Colours of the series, in order: the colour-blind friendly Okabe–Ito
/// set first, then darker tones, so that `maght bench`'s twelve series
/// (three backends × four map sizes) each get their own.
const PALETTE: [RGBColor; 12] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 0, 0),
    RGBColor(117, 112, 179),
    RGBColor(102, 166, 30),
    RGBColor(166, 118, 29),
    RGBColor(231, 41, 138),
    RGBColor(128, 128, 128),
];

/// The colour of series `i`.
pub fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

fn plot_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::io(path, std::io::Error::other(e.to_string()))
}

fn range(values: impl Iterator<Item = f64>, scale: Scale) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite() && (scale == Scale::Linear || *v > 0.0)) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (if scale == Scale::Log { 1.0 } else { 0.0 }, 1.0);
    }
    match scale {
        Scale::Linear => {
            let pad = ((hi - lo) * 0.05).max(1e-9);
            (lo - pad, hi + pad)
        }
        Scale::Log => (lo / 1.5, hi * 1.5),
    }
}

/// A line chart with markers, one line per series, written as a PNG.
#[allow(clippy::too_many_arguments)]
pub fn line_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    scales: (Scale, Scale),
    y_range: Option<(f64, f64)>,
) -> Result<()> {
    ensure_font();
    let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
    let xr = range(
        series.iter().flat_map(|s| s.points.iter().map(|p| p.0)),
        scales.0,
    );
    let yr = y_range.unwrap_or_else(|| {
        range(
            series.iter().flat_map(|s| s.points.iter().map(|p| p.1)),
            scales.1,
        )
    });
    draw_lines(&root, path, title, x_label, y_label, series, scales, xr, yr)?;
    root.present().map_err(|e| plot_err(path, e))
}

#[allow(clippy::too_many_arguments)]
fn draw_lines(
    root: &DrawingArea<BitMapBackend, Shift>,
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    scales: (Scale, Scale),
    xr: (f64, f64),
    yr: (f64, f64),
) -> Result<()> {
    macro_rules! draw {
        ($chart:expr) => {{
            let mut chart = $chart.map_err(|e| plot_err(path, e))?;
            chart
                .configure_mesh()
                .x_desc(x_label)
                .y_desc(y_label)
                .label_style(("sans-serif", 16))
                .draw()
                .map_err(|e| plot_err(path, e))?;
            for (i, s) in series.iter().enumerate() {
                let c = colour(i);
                chart
                    .draw_series(LineSeries::new(s.points.iter().copied(), c.stroke_width(2)))
                    .map_err(|e| plot_err(path, e))?
                    .label(s.name.clone())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                    });
                chart
                    .draw_series(s.points.iter().map(|&p| Circle::new(p, 4, c.filled())))
                    .map_err(|e| plot_err(path, e))?;
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 16))
                .draw()
                .map_err(|e| plot_err(path, e))?;
        }};
    }
    let mut builder = ChartBuilder::on(root);
    builder
        .caption(title, ("sans-serif", 24))
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(70);
    match scales {
        (Scale::Linear, Scale::Linear) => draw!(builder.build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)),
        (Scale::Log, Scale::Log) => {
            draw!(builder.build_cartesian_2d((xr.0..xr.1).log_scale(), (yr.0..yr.1).log_scale()))
        }
        (Scale::Linear, Scale::Log) => {
            draw!(builder.build_cartesian_2d(xr.0..xr.1, (yr.0..yr.1).log_scale()))
        }
        (Scale::Log, Scale::Linear) => {
            draw!(builder.build_cartesian_2d((xr.0..xr.1).log_scale(), yr.0..yr.1))
        }
    }
    Ok(())
}

/// Empirical cumulative distributions of named value lists.
pub fn cdf_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    data: &[(String, Vec<f64>)],
) -> Result<()> {
    let series: Vec<Series> = data
        .iter()
        .map(|(name, values)| {
            let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
            v.sort_by(f64::total_cmp);
            let n = v.len().max(1) as f64;
            let mut points = vec![(0.0, 0.0)];
            points.extend(v.iter().enumerate().map(|(i, &x)| (x, (i + 1) as f64 / n)));
            Series {
                name: format!("{name} (n = {})", v.len()),
                points,
            }
        })
        .collect();
    ensure_font();
    let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
    let xmax = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .fold(0.0f64, f64::max)
        .max(1e-6);
    // CDFs are steps; drawn as lines without markers.
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 24))
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..xmax * 1.02, 0.0..1.0)
        .map_err(|e| plot_err(path, e))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc("fraction of windows")
        .label_style(("sans-serif", 16))
        .draw()
        .map_err(|e| plot_err(path, e))?;
    for (i, s) in series.iter().enumerate() {
        let c = colour(i);
        let mut steps = Vec::with_capacity(2 * s.points.len());
        for w in s.points.windows(2) {
            steps.push(w[0]);
            steps.push((w[1].0, w[0].1));
        }
        if let Some(&last) = s.points.last() {
            steps.push(last);
        }
        chart
            .draw_series(LineSeries::new(steps, c.stroke_width(2)))
            .map_err(|e| plot_err(path, e))?
            .label(s.name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 16))
        .draw()
        .map_err(|e| plot_err(path, e))?;
    root.present().map_err(|e| plot_err(path, e))
}

/// A named set of points drawn in palette colour `.2`: `(name, points, colour)`.
pub type PointSet = (String, Vec<(f64, f64)>, usize);

/// A top view: map nodes as grey dots coloured by field magnitude, and
/// tracks and point sets on top.
pub struct TopView<'a> {
    /// Map nodes `(x, y, |B|)`.
    pub nodes: &'a [(f64, f64, f64)],
    /// Polylines.
    pub tracks: Vec<PointSet>,
    /// Marker sets.
    pub markers: Vec<PointSet>,
}

/// Draws a [`TopView`] as a PNG with equal axis scales.
pub fn top_view(path: &Path, title: &str, view: &TopView) -> Result<()> {
    ensure_font();
    let all_x = view
        .nodes
        .iter()
        .map(|n| n.0)
        .chain(view.tracks.iter().flat_map(|t| t.1.iter().map(|p| p.0)))
        .chain(view.markers.iter().flat_map(|t| t.1.iter().map(|p| p.0)));
    let all_y = view
        .nodes
        .iter()
        .map(|n| n.1)
        .chain(view.tracks.iter().flat_map(|t| t.1.iter().map(|p| p.1)))
        .chain(view.markers.iter().flat_map(|t| t.1.iter().map(|p| p.1)));
    let (x0, x1) = range(all_x, Scale::Linear);
    let (y0, y1) = range(all_y, Scale::Linear);
    let (w, h) = (
        1000u32,
        ((1000.0 * (y1 - y0) / (x1 - x0).max(1e-9)).clamp(300.0, 1600.0)) as u32 + 80,
    );
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 24))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| plot_err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| plot_err(path, e))?;
    let (b0, b1) = view
        .nodes
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), n| {
            (a.min(n.2), b.max(n.2))
        });
    chart
        .draw_series(view.nodes.iter().map(|&(x, y, b)| {
            let u = if b1 > b0 { (b - b0) / (b1 - b0) } else { 0.5 };
            let g = (215.0 - 150.0 * u) as u8;
            Circle::new((x, y), 2, RGBColor(g, g, g).filled())
        }))
        .map_err(|e| plot_err(path, e))?;
    for (name, pts, c) in &view.tracks {
        let col = colour(*c);
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), col.stroke_width(2)))
            .map_err(|e| plot_err(path, e))?
            .label(name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
    }
    for (name, pts, c) in &view.markers {
        let col = colour(*c);
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 4, col.filled())))
            .map_err(|e| plot_err(path, e))?
            .label(name.clone())
            .legend(move |(x, y)| Circle::new((x + 10, y), 4, col.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| plot_err(path, e))?;
    root.present().map_err(|e| plot_err(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plots_are_written_without_system_fonts() {
        let dir = tempfile::tempdir().unwrap();
        let s = vec![Series {
            name: "recall".into(),
            points: vec![(3.0, 0.2), (6.0, 0.6), (12.0, 0.9)],
        }];
        let p = dir.path().join("line.png");
        line_chart(
            &p,
            "t",
            "x",
            "y",
            &s,
            (Scale::Linear, Scale::Linear),
            Some((0.0, 1.0)),
        )
        .unwrap();
        let log = dir.path().join("log.png");
        line_chart(&log, "t", "x", "y", &s, (Scale::Log, Scale::Log), None).unwrap();
        let cdf = dir.path().join("cdf.png");
        cdf_chart(&cdf, "t", "error (m)", &[("a".into(), vec![0.1, 0.3, 0.2])]).unwrap();
        let top = dir.path().join("top.png");
        let nodes = vec![(0.0, 0.0, 40.0), (5.0, 2.0, 50.0)];
        top_view(
            &top,
            "t",
            &TopView {
                nodes: &nodes,
                tracks: vec![("gt".into(), vec![(0.0, 0.0), (4.0, 1.0)], 0)],
                markers: vec![],
            },
        )
        .unwrap();
        for f in [p, log, cdf, top] {
            let bytes = std::fs::read(&f).unwrap();
            assert_eq!(&bytes[1..4], b"PNG", "{}", f.display());
            assert!(bytes.len() > 2000);
        }
    }
}
