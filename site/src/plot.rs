//! Chart kinds drawn with plotters, each to an SVG and a PNG of the same layout.
//!
//! PNG text is drawn with the bundled DejaVu Sans (`assets/`, through ab_glyph), so no system
//! font library is needed; SVG text names `sans-serif` and the viewer's font draws it.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::SiteError;

/// The palette series are drawn in (Tableau 20: the ten strong colours, then their light
/// variants), by [`Series::color`] (or the series index where it names none).
pub const PALETTE: [RGBColor; 20] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
    RGBColor(174, 199, 232),
    RGBColor(255, 187, 120),
    RGBColor(152, 223, 138),
    RGBColor(255, 152, 150),
    RGBColor(197, 176, 213),
    RGBColor(196, 156, 148),
    RGBColor(247, 182, 210),
    RGBColor(199, 199, 199),
    RGBColor(219, 219, 141),
    RGBColor(158, 218, 229),
];

fn color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

static FONT: std::sync::Once = std::sync::Once::new();

fn register_font() {
    FONT.call_once(|| {
        plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            include_bytes!("../assets/DejaVuSans.ttf"),
        )
        .unwrap_or_else(|_| unreachable!("the bundled font parses"));
    });
}

/// One line: `(x, y, half-width of its band or whisker)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend entry.
    pub label: String,
    /// Points, by x.
    pub points: Vec<(f64, f64, f64)>,
    /// Its colour, an index into [`PALETTE`] (`None`: the series' index in its chart). One
    /// embedder keeps one colour across panels and figures (`figures::Names`).
    pub color: Option<usize>,
}

/// One bar of a [`Chart::Bars`].
#[derive(Debug, Clone, PartialEq)]
pub struct Bar {
    /// Label drawn on it.
    pub label: String,
    /// Its length.
    pub value: f64,
    /// Interval, when there is one.
    pub interval: Option<(f64, f64)>,
    /// Colour, as [`Series::color`].
    pub color: Option<usize>,
}

/// What a chart shows.
#[derive(Debug, Clone, PartialEq)]
pub enum Chart {
    /// Lines with whiskers (mean ± spread), series offset a little along x so whiskers do not
    /// hide each other.
    Whiskers {
        /// Lines.
        series: Vec<Series>,
    },
    /// Lines with shaded bands (mean ± spread); a spread of 0 draws the line only.
    Bands {
        /// Lines.
        series: Vec<Series>,
    },
    /// Horizontal bars with interval whiskers: `(label, value, low, high)`.
    Bars {
        /// Bars, top to bottom.
        bars: Vec<Bar>,
    },
    /// A matrix of shares in `[0, 1]`, `cells[row][col]`, row 0 at the bottom; the darkest
    /// cell is the largest.
    Heatmap {
        /// Cells.
        cells: Vec<Vec<f64>>,
    },
}

/// A chart with its title and axes, and the panels beside it.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    /// Title above the panel.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// The chart.
    pub chart: Chart,
}

/// A figure: panels side by side (wrapping after `columns`).
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// File stem.
    pub name: String,
    /// Panels.
    pub panels: Vec<Panel>,
    /// Panels per row.
    pub columns: usize,
    /// Size of one panel in pixels.
    pub panel_size: (u32, u32),
}

type DrawResult = Result<(), String>;

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

fn range(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let span = (hi - lo).max(1e-9);
    (lo - pad * span, hi + pad * span)
}

fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &Panel) -> DrawResult {
    let mut builder = ChartBuilder::on(area);
    let title_size = if area.dim_in_pixel().0 >= 560 { 17 } else { 13 };
    builder
        .caption(&p.title, ("sans-serif", title_size))
        .margin(12)
        .x_label_area_size(38)
        .y_label_area_size(58);
    match &p.chart {
        Chart::Whiskers { series } => draw_lines(builder, p, series, true),
        Chart::Bands { series } => draw_lines(builder, p, series, false),
        Chart::Bars { bars } => draw_bars(builder, p, bars),
        Chart::Heatmap { cells } => draw_heatmap(builder, p, cells),
    }
}

#[expect(clippy::cast_precision_loss, reason = "a handful of series")]
fn draw_lines<DB: DrawingBackend>(
    mut builder: ChartBuilder<'_, '_, DB>,
    p: &Panel,
    series: &[Series],
    whiskers: bool,
) -> DrawResult {
    let (x0, x1) = range(
        series.iter().flat_map(|s| s.points.iter().map(|q| q.0)),
        0.04,
    );
    let (y0, y1) = range(
        series
            .iter()
            .flat_map(|s| s.points.iter().flat_map(|q| [q.1 - q.2, q.1 + q.2])),
        0.06,
    );
    let mut chart = builder.build_cartesian_2d(x0..x1, y0..y1).map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(&p.x_label)
        .y_desc(&p.y_label)
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .label_style(("sans-serif", 12))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(err)?;
    let n = series.len().max(1) as f64;
    let step = if whiskers {
        let xs: Vec<f64> = series
            .iter()
            .flat_map(|s| s.points.iter().map(|q| q.0))
            .collect();
        let mut d: Vec<f64> = xs
            .windows(2)
            .map(|w| (w[1] - w[0]).abs())
            .filter(|d| *d > 0.0)
            .collect();
        d.sort_by(f64::total_cmp);
        d.first().copied().unwrap_or(1.0) * 0.5 / n
    } else {
        0.0
    };
    for (i, s) in series.iter().enumerate() {
        let c = color(s.color.unwrap_or(i));
        let dx = (i as f64 - (n - 1.0) / 2.0) * step;
        if whiskers {
            chart
                .draw_series(s.points.iter().map(|&(x, y, h)| {
                    PathElement::new(vec![(x + dx, y - h), (x + dx, y + h)], c.stroke_width(1))
                }))
                .map_err(err)?;
            chart
                .draw_series(
                    s.points
                        .iter()
                        .map(|&(x, y, _)| Circle::new((x + dx, y), 3, c.filled())),
                )
                .map_err(err)?;
        } else if s.points.iter().any(|q| q.2 > 0.0) {
            let mut band: Vec<(f64, f64)> = s.points.iter().map(|&(x, y, h)| (x, y + h)).collect();
            band.extend(s.points.iter().rev().map(|&(x, y, h)| (x, y - h)));
            chart
                .draw_series(std::iter::once(Polygon::new(band, c.mix(0.18).filled())))
                .map_err(err)?;
        }
        chart
            .draw_series(LineSeries::new(
                s.points.iter().map(|&(x, y, _)| (x + dx, y)),
                c.stroke_width(2),
            ))
            .map_err(err)?
            .label(&s.label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .label_font(("sans-serif", 12))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(180, 180, 180))
        .position(legend_corner(series, (x0, x1), (y0, y1)))
        .draw()
        .map_err(err)?;
    Ok(())
}

/// A tick label: whole numbers without decimals (`12`, not `12.0`), others with as few as show
/// them (`0.25`, `1.5`).
fn tick(v: &f64) -> String {
    if (v - v.round()).abs() < 1e-9 {
        format!("{:.0}", v.round())
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// The corner of a line chart where the legend hides the fewest data points (upper right on a
/// tie): rising curves (accuracies) leave the lower right free, falling ones (losses) the
/// upper right. The legend is taken as a third of the width and about 0.06 of the height per
/// series (12 px labels on a ~330 px plot); points, not the segments between them, are counted.
#[expect(clippy::cast_precision_loss, reason = "a handful of series")]
fn legend_corner(series: &[Series], x: (f64, f64), y: (f64, f64)) -> SeriesLabelPosition {
    let (w, h) = (0.34, (0.06 * series.len() as f64 + 0.03).min(0.95));
    let hidden = |right: bool, upper: bool| {
        series
            .iter()
            .flat_map(|s| &s.points)
            .filter(|q| {
                let fx = (q.0 - x.0) / (x.1 - x.0).max(1e-12);
                let fy = (q.1 - y.0) / (y.1 - y.0).max(1e-12);
                (if right { fx >= 1.0 - w } else { fx <= w })
                    && (if upper { fy >= 1.0 - h } else { fy <= h })
            })
            .count()
    };
    let corners = [(true, true), (true, false), (false, true), (false, false)];
    let (right, upper) = corners
        .into_iter()
        .min_by_key(|&(r, u)| hidden(r, u))
        .expect("four corners");
    match (right, upper) {
        (true, true) => SeriesLabelPosition::UpperRight,
        (true, false) => SeriesLabelPosition::LowerRight,
        (false, true) => SeriesLabelPosition::UpperLeft,
        (false, false) => SeriesLabelPosition::LowerLeft,
    }
}

#[expect(clippy::cast_precision_loss, reason = "a handful of bars")]
fn draw_bars<DB: DrawingBackend>(
    mut builder: ChartBuilder<'_, '_, DB>,
    p: &Panel,
    bars: &[Bar],
) -> DrawResult {
    let (lo, hi) = range(
        bars.iter().flat_map(|b| {
            let (l, h) = b.interval.unwrap_or((b.value, b.value));
            [b.value, l, h, 0.0]
        }),
        0.05,
    );
    let n = bars.len();
    // At least four bar slots, so one bar is not a wall.
    let slots = n.max(4);
    let mut chart = builder
        .y_label_area_size(0)
        .build_cartesian_2d(lo..hi, 0.0..slots as f64)
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_y_mesh()
        .disable_y_axis()
        .x_desc(&p.x_label)
        .x_label_formatter(&tick)
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(err)?;
    for (i, bar) in bars.iter().enumerate() {
        let (label, v) = (&bar.label, &bar.value);
        let y = (slots - 1 - i) as f64;
        let c = color(bar.color.unwrap_or(i));
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(0.0_f64.max(lo), y + 0.15), (*v, y + 0.85)],
                c.mix(0.75).filled(),
            )))
            .map_err(err)?;
        if let Some((l, h)) = &bar.interval {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(*l, y + 0.5), (*h, y + 0.5)],
                    BLACK.stroke_width(2),
                )))
                .map_err(err)?;
        }
        chart
            .draw_series(std::iter::once(Text::new(
                format!("{label}  {v:.3}"),
                (lo + 0.01 * (hi - lo), y + 0.93),
                ("sans-serif", 12),
            )))
            .map_err(err)?;
    }
    Ok(())
}

fn draw_heatmap<DB: DrawingBackend>(
    mut builder: ChartBuilder<'_, '_, DB>,
    p: &Panel,
    cells: &[Vec<f64>],
) -> DrawResult {
    let n = cells.len();
    let m = cells.first().map_or(0, Vec::len);
    let mut chart = builder.build_cartesian_2d(0..m, 0..n).map_err(err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(&p.x_label)
        .y_desc(&p.y_label)
        .label_style(("sans-serif", 11))
        .draw()
        .map_err(err)?;
    // Shaded relative to the largest cell, so a diffuse matrix still shows its shape.
    let top = cells
        .iter()
        .flatten()
        .copied()
        .fold(0.0_f64, f64::max)
        .max(1e-12);
    chart
        .draw_series(cells.iter().enumerate().flat_map(|(r, row)| {
            row.iter().enumerate().map(move |(c, &v)| {
                #[expect(
                    clippy::cast_possible_truncation,
                    clippy::cast_sign_loss,
                    reason = "in 0..=255"
                )]
                let shade = (255.0 * (1.0 - (v / top).clamp(0.0, 1.0))) as u8;
                Rectangle::new(
                    [(c, r), (c + 1, r + 1)],
                    RGBColor(shade, shade, 255).filled(),
                )
            })
        }))
        .map_err(err)?;
    Ok(())
}

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, f: &Figure) -> DrawResult {
    root.fill(&WHITE).map_err(err)?;
    let columns = f.columns.clamp(1, f.panels.len().max(1));
    let rows = f.panels.len().div_ceil(columns).max(1);
    let areas = root.split_evenly((rows, columns));
    for (area, panel) in areas.iter().zip(&f.panels) {
        draw_panel(area, panel)?;
    }
    root.present().map_err(err)
}

impl Figure {
    /// The whole figure's size in pixels.
    pub fn size(&self) -> (u32, u32) {
        let columns = self.columns.clamp(1, self.panels.len().max(1));
        let rows = self.panels.len().div_ceil(columns).max(1);
        let c = u32::try_from(columns).unwrap_or(1);
        let r = u32::try_from(rows).unwrap_or(1);
        (self.panel_size.0 * c, self.panel_size.1 * r)
    }

    /// Writes `dir/<name>.svg` and `dir/<name>.png` (each through a temporary name); returns
    /// both paths.
    pub fn write(&self, dir: &Path) -> Result<[PathBuf; 2], SiteError> {
        register_font();
        let (w, h) = self.size();
        let svg_path = dir.join(format!("{}.svg", self.name));
        let png_path = dir.join(format!("{}.png", self.name));
        let fail = |path: &Path, message: String| SiteError::File {
            path: path.display().to_string(),
            message,
        };
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
            draw(&root, self).map_err(|m| fail(&svg_path, m))?;
        }
        let mut rgb = vec![0u8; (w as usize) * (h as usize) * 3];
        {
            let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
            draw(&root, self).map_err(|m| fail(&png_path, m))?;
        }
        let png =
            phasebench_dataset::image::encode_png(&rgb, w, h).map_err(|m| fail(&png_path, m))?;
        crate::write_atomic(&svg_path, svg.as_bytes())?;
        crate::write_atomic(&png_path, &png)?;
        Ok([png_path, svg_path])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve(label: &str, ys: &[f64]) -> Series {
        Series {
            label: label.into(),
            points: ys
                .iter()
                .enumerate()
                .map(|(i, &y)| (f64::from(u8::try_from(i).unwrap()), y, 0.0))
                .collect(),
            color: None,
        }
    }

    #[test]
    fn ticks_show_whole_numbers_without_decimals() {
        assert_eq!(tick(&12.0), "12");
        assert_eq!(tick(&-4.0), "-4");
        assert_eq!(tick(&0.25), "0.25");
        assert_eq!(tick(&1.5), "1.5");
        assert_eq!(tick(&0.1234), "0.123");
    }

    #[test]
    fn the_legend_goes_where_the_curves_are_not() {
        let x = (0.0, 9.0);
        let y = (0.0, 1.0);
        // Rising curves end high on the right: the legend moves to the lower right.
        let rising = [curve(
            "a",
            &[0.1, 0.3, 0.5, 0.7, 0.8, 0.85, 0.9, 0.92, 0.95, 0.96],
        )];
        assert!(matches!(
            legend_corner(&rising, x, y),
            SeriesLabelPosition::LowerRight
        ));
        // Falling curves end low: the upper right is free, and it is the default.
        let falling = [curve(
            "b",
            &[0.95, 0.6, 0.4, 0.3, 0.2, 0.15, 0.1, 0.08, 0.06, 0.05],
        )];
        assert!(matches!(
            legend_corner(&falling, x, y),
            SeriesLabelPosition::UpperRight
        ));
        // One curve rising to the upper right, one flat along the bottom: only the upper left
        // is free.
        let both = [
            curve("c", &[0.1, 0.3, 0.5, 0.7, 0.8, 0.85, 0.9, 0.92, 0.95, 0.96]),
            curve("d", &[0.05; 10]),
        ];
        assert!(matches!(
            legend_corner(&both, x, y),
            SeriesLabelPosition::UpperLeft
        ));
    }
}
