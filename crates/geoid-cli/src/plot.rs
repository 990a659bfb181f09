//! Line charts of benchmark and training results, drawn with plotters. The SVG and the PNG come
//! from one drawing function so that they cannot disagree. Text is set in DejaVu Sans, compiled
//! into the binary: the PNG must read the same on a CI runner or a user's machine without fonts,
//! and the SVG's layout (legend columns, label room) is measured with the same glyphs.

use std::ops::Range;
use std::path::Path;
use std::sync::OnceLock;

use anyhow::{anyhow, ensure, Result};
use geoid_core::io::atomic::write_bytes_atomic;
use geoid_core::io::image::{write_png, PngBits};
use geoid_core::map::Map;
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// One line: points `(x, y, std)`.
pub struct Series {
    /// Legend text.
    pub label: String,
    /// RGB in [0, 1].
    pub colour: [f32; 3],
    /// Dashed instead of solid.
    pub dashed: bool,
    /// Points in x order.
    pub points: Vec<(f64, f64, f64)>,
}

/// One chart.
pub struct Panel {
    /// Title above the chart.
    pub title: String,
    /// The lines.
    pub series: Vec<Series>,
}

/// How x values map to the axis.
#[derive(Clone, Copy)]
pub enum XAxis {
    /// Even spacing per doubling, a tick at every x of the data: view counts (4, 8, 16, 32),
    /// where each step doubles the views.
    Log2,
    /// From 0, ticks at round numbers: training steps.
    Linear,
}

/// Panels side by side, sharing the x range, the y label and the legend (the first panel's
/// series: every panel draws the same ones).
pub struct Figure {
    /// The charts.
    pub panels: Vec<Panel>,
    /// Label under every x axis.
    pub x_label: String,
    /// Label of the leftmost y axis.
    pub y_label: String,
    /// Scale of the x axes.
    pub x_axis: XAxis,
}

const FONT: &str = "sans-serif";
const PANEL_W: u32 = 420;
const PANEL_H: u32 = 340;
const LEGEND_ROW: u32 = 24;
const LEGEND_PAD: u32 = 12;
const LEGEND_SAMPLE: u32 = 36;
/// Between a legend entry's text and the next entry's sample.
const LEGEND_GAP: u32 = 28;

/// Registers the embedded font once per process: plotters' ab_glyph text looks fonts up by
/// family name in a global table and fails on a family it does not hold.
fn embedded_font() -> Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(
            FONT,
            FontStyle::Normal,
            include_bytes!("../assets/DejaVuSans.ttf"),
        )
        .is_ok()
    });
    ensure!(ok, "the embedded plot font does not parse");
    Ok(())
}

fn rgb(c: [f32; 3]) -> RGBColor {
    let u = |v: f32| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    RGBColor(u(c[0]), u(c[1]), u(c[2]))
}

/// Tick text without float noise: 0.15 rather than 0.15000000000000002, 1000 rather than 1000.0.
fn tick_label(v: f64) -> String {
    let s = format!("{v:.4}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// The smallest of 1, 2, 2.5 or 5 x 10^k at or above `v` (an axis end or step with round ticks).
fn nice_max(v: f64) -> f64 {
    if !(v.is_finite() && v > 0.0) {
        return 1.0;
    }
    let e = 10f64.powf(v.log10().floor());
    [1.0, 2.0, 2.5, 5.0, 10.0]
        .into_iter()
        .map(|m| m * e)
        .find(|&m| m >= v * 0.999_999)
        .unwrap_or(10.0 * e)
}

/// Round ticks from 0 to `hi`, about five of them.
fn linear_ticks(hi: f64) -> Vec<f64> {
    let step = nice_max(hi / 5.0);
    (0..)
        .map(|k| k as f64 * step)
        .take_while(|&t| t <= hi * (1.0 + 1e-9))
        .collect()
}

/// An axis with its ticks chosen here: plotters' own picks "nice" values, which on a log2 axis
/// are not the view counts, and drops ticks when the labels crowd. Labels (set per chart) come
/// from the tick values, so the `Debug` formatting this asks for is never used.
struct Ticked {
    span: RangedCoordf64,
    ticks: Vec<f64>,
}

impl Ticked {
    fn new(span: Range<f64>, ticks: Vec<f64>) -> Self {
        Ticked {
            span: span.into(),
            ticks,
        }
    }
}

impl Ranged for Ticked {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.span.map(value, limit)
    }

    fn key_points<H: KeyPointHint>(&self, hint: H) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            self.ticks.clone()
        }
    }

    fn range(&self) -> Range<f64> {
        self.span.range()
    }
}

/// Where the legend entries go: their top-left corners in the strip below the panels, in
/// columns of the widest entry's width.
struct Layout {
    width: u32,
    height: u32,
    entries: Vec<(i32, i32)>,
}

impl Figure {
    fn legend(&self) -> &[Series] {
        self.panels.first().map_or(&[], |p| &p.series)
    }

    fn layout(&self) -> Result<Layout> {
        let width = PANEL_W * self.panels.len().max(1) as u32;
        let font = (FONT, 14).into_font();
        let mut entry_w = 0;
        for s in self.legend() {
            let (w, _) = font
                .box_size(&s.label)
                .map_err(|e| anyhow!("measuring legend text: {e:?}"))?;
            entry_w = entry_w.max(LEGEND_SAMPLE + 8 + w + LEGEND_GAP);
        }
        let n = self.legend().len();
        let fit = ((width - 2 * LEGEND_PAD) / entry_w.max(1)).max(1) as usize;
        // As few rows as fit, filled evenly: 6 entries in 4 columns would split the true and
        // the perturbed geometry's series across rows, in 3 columns each row holds one.
        let rows = n.div_ceil(fit);
        let columns = n.div_ceil(rows.max(1)).max(1);
        let rows = rows as u32;
        let entries = (0..n)
            .map(|i| {
                let (r, c) = ((i / columns) as u32, (i % columns) as u32);
                (
                    (LEGEND_PAD + c * entry_w) as i32,
                    (LEGEND_PAD / 2 + r * LEGEND_ROW) as i32,
                )
            })
            .collect();
        let height = PANEL_H
            + if rows > 0 {
                rows * LEGEND_ROW + LEGEND_PAD
            } else {
                0
            };
        Ok(Layout {
            width,
            height,
            entries,
        })
    }

    /// The x axis shared by every panel, in axis units (log2 of x for [`XAxis::Log2`]), with
    /// its ticks.
    fn x_coord(&self) -> Ticked {
        let mut xs: Vec<f64> = self
            .panels
            .iter()
            .flat_map(|p| p.series.iter().flat_map(|s| s.points.iter().map(|q| q.0)))
            .filter(|x| x.is_finite())
            .collect();
        xs.sort_by(f64::total_cmp);
        xs.dedup();
        match self.x_axis {
            XAxis::Log2 => {
                let ticks: Vec<f64> = xs.iter().filter(|&&x| x > 0.0).map(|x| x.log2()).collect();
                let (lo, hi) = match (ticks.first(), ticks.last()) {
                    (Some(&lo), Some(&hi)) => (lo, hi),
                    _ => (0.0, 1.0),
                };
                // Room for the end markers and error bars, which would be cut in half at the
                // frame; a single view count gets a chart around it.
                let pad = if hi > lo {
                    (0.06 * (hi - lo)).max(0.15)
                } else {
                    0.5
                };
                Ticked::new((lo - pad)..(hi + pad), ticks)
            }
            XAxis::Linear => {
                let hi = xs.last().copied().filter(|&x| x > 0.0).unwrap_or(1.0);
                Ticked::new(0.0..hi * 1.02, linear_ticks(hi))
            }
        }
    }

    fn x_of(&self, x: f64) -> f64 {
        match self.x_axis {
            XAxis::Log2 => x.log2(),
            XAxis::Linear => x,
        }
    }

    fn tick_of(&self, v: f64) -> String {
        match self.x_axis {
            XAxis::Log2 => tick_label(v.exp2()),
            XAxis::Linear => tick_label(v),
        }
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        layout: &Layout,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        root.fill(&WHITE)?;
        let (charts, legend) = root.split_vertically(PANEL_H);
        let cells = charts.split_evenly((1, self.panels.len().max(1)));
        let tick = |v: &f64| self.tick_of(*v);
        let y_tick = |v: &f64| tick_label(*v);
        for (k, (panel, cell)) in self.panels.iter().zip(&cells).enumerate() {
            let y_hi = nice_max(
                panel
                    .series
                    .iter()
                    .flat_map(|s| s.points.iter().map(|q| q.1 + q.2.max(0.0)))
                    .filter(|y| y.is_finite())
                    .fold(0.0, f64::max),
            );
            let mut chart = ChartBuilder::on(cell)
                .caption(&panel.title, (FONT, 18))
                .margin(10)
                .margin_right(18)
                .x_label_area_size(44)
                .y_label_area_size(64)
                .build_cartesian_2d(self.x_coord(), Ticked::new(0.0..y_hi, linear_ticks(y_hi)))?;
            let mut mesh = chart.configure_mesh();
            mesh.bold_line_style(RGBColor(225, 225, 225))
                .light_line_style(TRANSPARENT)
                .label_style((FONT, 14))
                .axis_desc_style((FONT, 16))
                .x_label_formatter(&tick)
                .y_label_formatter(&y_tick)
                .x_desc(self.x_label.as_str());
            if k == 0 {
                mesh.y_desc(self.y_label.as_str());
            }
            mesh.draw()?;
            for s in &panel.series {
                let colour = rgb(s.colour);
                // In axis units; a view count of 0 has no place on a log axis.
                let pts: Vec<(f64, f64, f64)> = s
                    .points
                    .iter()
                    .map(|&(x, y, e)| (self.x_of(x), y, e))
                    .filter(|p| p.0.is_finite())
                    .collect();
                let xy = || pts.iter().map(|p| (p.0, p.1));
                let line = colour.stroke_width(2);
                if s.dashed {
                    chart.draw_series(DashedLineSeries::new(xy(), 8, 5, line))?;
                } else {
                    chart.draw_series(LineSeries::new(xy(), line))?;
                }
                // Drawn in pixels rather than as plotters' ErrorBar, which adds a ring at the
                // mean that reads as a second, larger marker.
                let area = chart.plotting_area();
                for &(x, y, e) in pts.iter().filter(|p| p.2 > 0.0) {
                    let (px, lo) = area.map_coordinate(&(x, (y - e).max(0.0)));
                    let (_, hi) = area.map_coordinate(&(x, y + e));
                    for ends in [
                        [(px, lo), (px, hi)],
                        [(px - 4, lo), (px + 4, lo)],
                        [(px - 4, hi), (px + 4, hi)],
                    ] {
                        root.draw(&PathElement::new(ends, colour.stroke_width(1)))?;
                    }
                }
                chart.draw_series(xy().map(|p| Circle::new(p, 3, colour.filled())))?;
            }
        }
        let text = TextStyle::from((FONT, 14).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
        for (s, &(x, y)) in self.legend().iter().zip(&layout.entries) {
            let colour = rgb(s.colour);
            let mid = y + LEGEND_ROW as i32 / 2;
            let ends = [(x, mid), (x + LEGEND_SAMPLE as i32, mid)];
            if s.dashed {
                legend.draw(&DashedPathElement::new(ends, 8, 5, colour.stroke_width(2)))?;
            } else {
                legend.draw(&PathElement::new(ends, colour.stroke_width(2)))?;
            }
            legend.draw(&Circle::new(
                (x + LEGEND_SAMPLE as i32 / 2, mid),
                3,
                colour.filled(),
            ))?;
            legend.draw_text(&s.label, &text, (x + LEGEND_SAMPLE as i32 + 8, mid))?;
        }
        Ok(())
    }

    /// Writes `NAME.svg` and `NAME.png` in `dir`, the pair every plotting command writes;
    /// gives their paths, for the user.
    pub fn write_svg_and_png(&self, dir: &Path, name: &str) -> Result<String> {
        let base = dir.join(name);
        self.write_svg(&base.with_extension("svg"))?;
        self.write_png(&base.with_extension("png"))?;
        Ok(format!("{}.{{svg,png}}", base.display()))
    }

    /// Writes the figure as SVG (atomically).
    pub fn write_svg(&self, path: &Path) -> Result<()> {
        embedded_font()?;
        let layout = self.layout()?;
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, (layout.width, layout.height))
                .into_drawing_area();
            self.draw(&root, &layout)
                .and_then(|()| root.present())
                .map_err(|e| anyhow!("drawing {}: {e}", path.display()))?;
        }
        write_bytes_atomic(path, svg.as_bytes())?;
        Ok(())
    }

    /// Writes the figure as an 8-bit RGB PNG (atomically).
    pub fn write_png(&self, path: &Path) -> Result<()> {
        embedded_font()?;
        let layout = self.layout()?;
        let (w, h) = (layout.width as usize, layout.height as usize);
        let mut rgb = vec![255u8; w * h * 3];
        {
            let root = BitMapBackend::with_buffer(&mut rgb, (layout.width, layout.height))
                .into_drawing_area();
            self.draw(&root, &layout)
                .and_then(|()| root.present())
                .map_err(|e| anyhow!("drawing {}: {e}", path.display()))?;
        }
        let mut map = Map::filled(w, h, 3, 0.0);
        for (v, &b) in map.data.iter_mut().zip(&rgb) {
            *v = f32::from(b) / 255.0;
        }
        write_png(path, &map, PngBits::Eight, false)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_axis_ends_and_ticks() {
        assert_eq!(nice_max(0.037), 0.05);
        assert_eq!(nice_max(0.2), 0.2);
        assert_eq!(nice_max(0.21), 0.25);
        assert_eq!(nice_max(7.0), 10.0);
        assert_eq!(nice_max(0.0), 1.0);
        let t: Vec<String> = linear_ticks(0.25).into_iter().map(tick_label).collect();
        assert_eq!(t, ["0", "0.05", "0.1", "0.15", "0.2", "0.25"]);
        let t: Vec<String> = linear_ticks(3937.0).into_iter().map(tick_label).collect();
        assert_eq!(t, ["0", "1000", "2000", "3000"]);
    }

    fn figure(panels: usize) -> Figure {
        let series = |label: &str, colour, dashed, scale: f64| Series {
            label: label.into(),
            colour,
            dashed,
            points: vec![
                (4.0, 0.1 * scale, 0.01),
                (8.0, 0.08 * scale, 0.02),
                (16.0, 0.05 * scale, 0.0),
                (32.0, 0.04 * scale, 0.01),
            ],
        };
        Figure {
            panels: (0..panels)
                .map(|k| Panel {
                    title: format!("panel {k}"),
                    series: vec![
                        series("input MAD (true geometry)", [1.0, 0.0, 0.0], false, 1.0),
                        series("input MAD (perturbed geometry)", [0.0, 0.0, 1.0], true, 2.0),
                        series("consensus error", [0.0, 0.6, 0.0], false, 0.5),
                    ],
                })
                .collect(),
            x_label: "views".into(),
            y_label: "MAD & error".into(),
            x_axis: XAxis::Log2,
        }
    }

    /// The contents of the SVG's `<text>` elements.
    fn texts(svg: &str) -> Vec<&str> {
        svg.split("</text>")
            .filter_map(|part| part.rsplit_once('>').map(|(_, t)| t.trim()))
            .filter(|t| !t.is_empty())
            .collect()
    }

    #[test]
    fn svg_holds_the_text_and_the_lines() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.svg");
        figure(2).write_svg(&path).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        let texts = texts(&svg);
        let count = |t: &str| texts.iter().filter(|&&x| x == t).count();
        // Each title; the y label once (shared), the x label under each panel; each legend
        // entry once.
        for (text, n) in [
            ("panel 0", 1),
            ("panel 1", 1),
            ("MAD &amp; error", 1),
            ("views", 2),
            ("input MAD (true geometry)", 1),
            ("input MAD (perturbed geometry)", 1),
            ("consensus error", 1),
        ] {
            assert_eq!(count(text), n, "{text} in {texts:?}");
        }
        // View counts as tick labels, not their log2.
        for t in ["4", "8", "16", "32"] {
            assert_eq!(count(t), 2, "tick {t} in {texts:?}");
        }
        assert_eq!(count("2"), 0, "{texts:?}");
        // 4 markers per series and panel, plus one per legend entry.
        assert_eq!(svg.matches("<circle").count(), 2 * 3 * 4 + 3);
        // The dashed series is drawn as separate dashes, so as more paths than the solid ones.
        let blue = svg.matches("stroke=\"#0000FF\"").count();
        let red = svg.matches("stroke=\"#FF0000\"").count();
        assert!(blue > red + 10, "blue {blue}, red {red}");
    }

    #[test]
    fn png_is_sized_from_the_panels_and_legend_and_draws_series_and_text() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.png");
        let fig = figure(3);
        fig.write_png(&path).unwrap();
        let png = geoid_core::io::image::read_image(&path).unwrap();
        let layout = fig.layout().unwrap();
        assert_eq!(
            (png.width, png.height),
            (3 * PANEL_W as usize, layout.height as usize)
        );
        // All three legend entries fit in one row of a 1260 px figure.
        assert_eq!(layout.height, PANEL_H + LEGEND_ROW + LEGEND_PAD);
        assert!(layout.entries.iter().all(|e| e.1 == layout.entries[0].1));
        let count = |x0: usize, x1: usize, y0: usize, y1: usize, f: &dyn Fn(&[f32]) -> bool| {
            (y0..y1)
                .flat_map(|y| (x0..x1).map(move |x| (x, y)))
                .filter(|&(x, y)| f(png.pixel(x, y)))
                .count()
        };
        let red = |p: &[f32]| p[0] > 0.9 && p[1] < 0.2 && p[2] < 0.2;
        let blue = |p: &[f32]| p[2] > 0.9 && p[0] < 0.2 && p[1] < 0.2;
        let dark = |p: &[f32]| p[0] < 0.3 && p[1] < 0.3 && p[2] < 0.3;
        for k in 0..3 {
            let (x0, x1) = (k * PANEL_W as usize, (k + 1) * PANEL_W as usize);
            let r = count(x0, x1, 0, PANEL_H as usize, &red);
            let b = count(x0, x1, 0, PANEL_H as usize, &blue);
            assert!(r > 300 && b > 200, "panel {k}: {r} red, {b} blue pixels");
            // Title, tick labels and axis text are drawn with the font.
            assert!(count(x0, x1, 0, 34, &dark) > 50, "panel {k}: no title");
            assert!(count(x0, x1, PANEL_H as usize - 44, PANEL_H as usize, &dark) > 100);
        }
        let legend_text = count(0, png.width, PANEL_H as usize, png.height, &dark);
        assert!(legend_text > 300, "{legend_text} dark legend pixels");
    }
}
