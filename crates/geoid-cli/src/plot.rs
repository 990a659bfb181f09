//! Line charts of benchmark results, written as SVG and as PNG from one description, so the
//! project needs no plotting crate: panels side by side, a log2 x axis (view counts), a linear
//! y axis from 0, one polyline per series with +-1 std error bars. The PNG draws its labels with
//! a built-in 3x5 pixel font (upper case), the SVG with real text.

use std::path::Path;

use anyhow::Result;
use geoid_core::io::atomic::write_bytes_atomic;
use geoid_core::io::image::{write_png, PngBits};
use geoid_core::map::Map;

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

/// Panels side by side, sharing the x label and the legend.
pub struct Figure {
    /// The charts.
    pub panels: Vec<Panel>,
    /// Label under every x axis.
    pub x_label: String,
    /// Label of every y axis.
    pub y_label: String,
}

const PANEL_W: f64 = 360.0;
const PANEL_H: f64 = 300.0;
const LEFT: f64 = 56.0;
const RIGHT: f64 = 16.0;
const TOP: f64 = 32.0;
const BOTTOM: f64 = 44.0;
const LEGEND_ROW: f64 = 16.0;

/// Drawing primitives in figure pixels, shared by both outputs.
enum Shape {
    Line {
        a: (f64, f64),
        b: (f64, f64),
        colour: [f32; 3],
        dashed: bool,
        width: f64,
    },
    Marker {
        at: (f64, f64),
        colour: [f32; 3],
    },
    Text {
        at: (f64, f64),
        text: String,
        centred: bool,
    },
}

impl Figure {
    fn legend_rows(&self) -> usize {
        self.panels
            .first()
            .map_or(0, |p| p.series.len().div_ceil(2))
    }

    fn size(&self) -> (f64, f64) {
        (
            PANEL_W * self.panels.len() as f64,
            PANEL_H + LEGEND_ROW * self.legend_rows() as f64 + 8.0,
        )
    }

    fn shapes(&self) -> Vec<Shape> {
        let mut out = Vec::new();
        let black = [0.0, 0.0, 0.0];
        let xs: Vec<f64> = self
            .panels
            .iter()
            .flat_map(|p| p.series.iter().flat_map(|s| s.points.iter().map(|q| q.0)))
            .collect();
        let (x_lo, x_hi) = xs
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        let (lx_lo, lx_hi) = (x_lo.max(1e-9).log2(), x_hi.max(1e-9).log2());
        let span = (lx_hi - lx_lo).max(1e-9);
        for (k, p) in self.panels.iter().enumerate() {
            let x0 = k as f64 * PANEL_W + LEFT;
            let x1 = (k + 1) as f64 * PANEL_W - RIGHT;
            let (y0, y1) = (TOP, PANEL_H - BOTTOM);
            let y_max = nice_max(
                p.series
                    .iter()
                    .flat_map(|s| s.points.iter().map(|q| q.1 + q.2))
                    .fold(0.0, f64::max),
            );
            let px = |x: f64| x0 + (x.max(1e-9).log2() - lx_lo) / span * (x1 - x0);
            let py = |y: f64| y1 - y / y_max * (y1 - y0);
            out.push(Shape::Text {
                at: ((x0 + x1) / 2.0, 16.0),
                text: p.title.clone(),
                centred: true,
            });
            for i in 0..=4 {
                let y = y_max * i as f64 / 4.0;
                out.push(Shape::Line {
                    a: (x0, py(y)),
                    b: (x1, py(y)),
                    colour: if i == 0 { black } else { [0.88, 0.88, 0.88] },
                    dashed: false,
                    width: 1.0,
                });
                out.push(Shape::Text {
                    at: (x0 - 30.0, py(y) - 3.0),
                    text: format!("{y:.3}"),
                    centred: true,
                });
            }
            out.push(Shape::Line {
                a: (x0, y0),
                b: (x0, y1),
                colour: black,
                dashed: false,
                width: 1.0,
            });
            let mut ticks: Vec<f64> = xs.clone();
            ticks.sort_by(f64::total_cmp);
            ticks.dedup();
            for &t in &ticks {
                out.push(Shape::Line {
                    a: (px(t), y1),
                    b: (px(t), y1 + 4.0),
                    colour: black,
                    dashed: false,
                    width: 1.0,
                });
                out.push(Shape::Text {
                    at: (px(t), y1 + 8.0),
                    text: format!("{t}"),
                    centred: true,
                });
            }
            out.push(Shape::Text {
                at: ((x0 + x1) / 2.0, y1 + 24.0),
                text: self.x_label.clone(),
                centred: true,
            });
            out.push(Shape::Text {
                at: (x0 + 4.0, y0 - 12.0),
                text: self.y_label.clone(),
                centred: false,
            });
            for s in &p.series {
                for w in s.points.windows(2) {
                    out.push(Shape::Line {
                        a: (px(w[0].0), py(w[0].1)),
                        b: (px(w[1].0), py(w[1].1)),
                        colour: s.colour,
                        dashed: s.dashed,
                        width: 2.0,
                    });
                }
                for &(x, y, e) in &s.points {
                    if e > 0.0 {
                        out.push(Shape::Line {
                            a: (px(x), py((y - e).max(0.0))),
                            b: (px(x), py(y + e)),
                            colour: s.colour,
                            dashed: false,
                            width: 1.0,
                        });
                    }
                    out.push(Shape::Marker {
                        at: (px(x), py(y)),
                        colour: s.colour,
                    });
                }
            }
        }
        if let Some(first) = self.panels.first() {
            for (i, s) in first.series.iter().enumerate() {
                let x = 16.0 + (i % 2) as f64 * self.size().0 / 2.0;
                let y = PANEL_H + LEGEND_ROW * (i / 2) as f64;
                out.push(Shape::Line {
                    a: (x, y + 3.0),
                    b: (x + 28.0, y + 3.0),
                    colour: s.colour,
                    dashed: s.dashed,
                    width: 2.0,
                });
                out.push(Shape::Text {
                    at: (x + 36.0, y),
                    text: s.label.clone(),
                    centred: false,
                });
            }
        }
        out
    }

    /// Writes the figure as SVG (atomically).
    pub fn write_svg(&self, path: &Path) -> Result<()> {
        let (w, h) = self.size();
        let hex = |c: [f32; 3]| {
            format!(
                "#{:02x}{:02x}{:02x}",
                (c[0] * 255.0) as u8,
                (c[1] * 255.0) as u8,
                (c[2] * 255.0) as u8
            )
        };
        let mut s = format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" font-family=\"sans-serif\" font-size=\"11\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
        );
        for shape in self.shapes() {
            match shape {
                Shape::Line {
                    a,
                    b,
                    colour,
                    dashed,
                    width,
                } => {
                    s += &format!(
                        "<line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"{}\" stroke-width=\"{width}\"{}/>\n",
                        a.0,
                        a.1,
                        b.0,
                        b.1,
                        hex(colour),
                        if dashed { " stroke-dasharray=\"6 4\"" } else { "" }
                    );
                }
                Shape::Marker { at, colour } => {
                    s += &format!(
                        "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"3\" fill=\"{}\"/>\n",
                        at.0,
                        at.1,
                        hex(colour)
                    );
                }
                Shape::Text { at, text, centred } => {
                    s += &format!(
                        "<text x=\"{:.1}\" y=\"{:.1}\"{}>{}</text>\n",
                        at.0,
                        at.1 + 9.0,
                        if centred {
                            " text-anchor=\"middle\""
                        } else {
                            ""
                        },
                        escape(&text)
                    );
                }
            }
        }
        s += "</svg>\n";
        write_bytes_atomic(path, s.as_bytes())?;
        Ok(())
    }

    /// Writes the figure as an 8-bit RGB PNG (atomically).
    pub fn write_png(&self, path: &Path) -> Result<()> {
        let (w, h) = self.size();
        let mut c = Canvas {
            map: Map::filled(w as usize, h as usize, 3, 1.0),
        };
        for shape in self.shapes() {
            match shape {
                Shape::Line {
                    a,
                    b,
                    colour,
                    dashed,
                    width,
                } => c.line(a, b, colour, dashed, width),
                Shape::Marker { at, colour } => c.square(at, 3.0, colour),
                Shape::Text { at, text, centred } => c.text(at, &text, centred),
            }
        }
        write_png(path, &c.map, PngBits::Eight, false)?;
        Ok(())
    }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// The smallest of 1, 2, 2.5 or 5 x 10^k at or above `v` (an axis end with round ticks).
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

struct Canvas {
    map: Map,
}

impl Canvas {
    fn put(&mut self, x: i64, y: i64, colour: [f32; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.map.width && (y as usize) < self.map.height {
            let i = (y as usize * self.map.width + x as usize) * 3;
            self.map.data[i..i + 3].copy_from_slice(&colour);
        }
    }

    fn square(&mut self, at: (f64, f64), half: f64, colour: [f32; 3]) {
        let (x0, x1) = ((at.0 - half).round() as i64, (at.0 + half).round() as i64);
        let (y0, y1) = ((at.1 - half).round() as i64, (at.1 + half).round() as i64);
        for y in y0..=y1 {
            for x in x0..=x1 {
                self.put(x, y, colour);
            }
        }
    }

    fn line(&mut self, a: (f64, f64), b: (f64, f64), colour: [f32; 3], dashed: bool, width: f64) {
        let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
        let steps = (len * 2.0).ceil().max(1.0) as usize;
        for i in 0..=steps {
            let t = i as f64 / steps as f64;
            // 6 px on, 4 px off, like the SVG dash array.
            if dashed && (t * len) % 10.0 >= 6.0 {
                continue;
            }
            let p = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
            self.square(p, (width - 1.0) / 2.0, colour);
        }
    }

    fn text(&mut self, at: (f64, f64), text: &str, centred: bool) {
        const SCALE: i64 = 2;
        let advance = 4 * SCALE;
        let width = text.chars().count() as i64 * advance;
        let x0 = at.0.round() as i64 - if centred { width / 2 } else { 0 };
        let y0 = at.1.round() as i64;
        for (k, ch) in text.chars().enumerate() {
            let rows = glyph(ch);
            for (r, bits) in rows.iter().enumerate() {
                for col in 0..3 {
                    if bits >> (2 - col) & 1 == 1 {
                        for dy in 0..SCALE {
                            for dx in 0..SCALE {
                                self.put(
                                    x0 + k as i64 * advance + col * SCALE + dx,
                                    y0 + r as i64 * SCALE + dy,
                                    [0.0, 0.0, 0.0],
                                );
                            }
                        }
                    }
                }
            }
        }
    }
}

/// A 3x5 glyph, one row per byte (bit 2 = left column); letters are drawn upper case and an
/// unknown character as a blank.
fn glyph(c: char) -> [u8; 5] {
    match c.to_ascii_uppercase() {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        'A' => [2, 5, 7, 5, 5],
        'B' => [6, 5, 6, 5, 6],
        'C' => [3, 4, 4, 4, 3],
        'D' => [6, 5, 5, 5, 6],
        'E' => [7, 4, 6, 4, 7],
        'F' => [7, 4, 6, 4, 4],
        'G' => [3, 4, 5, 5, 3],
        'H' => [5, 5, 7, 5, 5],
        'I' => [7, 2, 2, 2, 7],
        'J' => [1, 1, 1, 5, 2],
        'K' => [5, 5, 6, 5, 5],
        'L' => [4, 4, 4, 4, 7],
        'M' => [5, 7, 7, 5, 5],
        'N' => [6, 5, 5, 5, 5],
        'O' => [2, 5, 5, 5, 2],
        'P' => [6, 5, 6, 4, 4],
        'Q' => [2, 5, 5, 6, 3],
        'R' => [6, 5, 6, 5, 5],
        'S' => [3, 4, 2, 1, 6],
        'T' => [7, 2, 2, 2, 2],
        'U' => [5, 5, 5, 5, 7],
        'V' => [5, 5, 5, 5, 2],
        'W' => [5, 5, 7, 7, 5],
        'X' => [5, 5, 2, 5, 5],
        'Y' => [5, 5, 2, 2, 2],
        'Z' => [7, 1, 2, 4, 7],
        '.' => [0, 0, 0, 0, 2],
        '-' => [0, 0, 7, 0, 0],
        '+' => [0, 2, 7, 2, 0],
        '/' => [1, 1, 2, 4, 4],
        '(' => [1, 2, 2, 2, 1],
        ')' => [4, 2, 2, 2, 4],
        ':' => [0, 2, 0, 2, 0],
        '=' => [0, 7, 0, 7, 0],
        '_' => [0, 0, 0, 0, 7],
        _ => [0; 5],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_axis_ends() {
        assert_eq!(nice_max(0.037), 0.05);
        assert_eq!(nice_max(0.2), 0.2);
        assert_eq!(nice_max(0.21), 0.25);
        assert_eq!(nice_max(7.0), 10.0);
        assert_eq!(nice_max(0.0), 1.0);
    }

    #[test]
    fn both_outputs_draw_the_series() {
        let fig = Figure {
            panels: vec![Panel {
                title: "albedo".into(),
                series: vec![Series {
                    label: "input".into(),
                    colour: [1.0, 0.0, 0.0],
                    dashed: false,
                    points: vec![(4.0, 0.1, 0.01), (8.0, 0.05, 0.0)],
                }],
            }],
            x_label: "views".into(),
            y_label: "MAD".into(),
        };
        let dir = tempfile::tempdir().unwrap();
        fig.write_svg(&dir.path().join("f.svg")).unwrap();
        fig.write_png(&dir.path().join("f.png")).unwrap();
        let svg = std::fs::read_to_string(dir.path().join("f.svg")).unwrap();
        // One segment between the two points, in red, and both markers.
        assert_eq!(
            svg.matches("stroke=\"#ff0000\" stroke-width=\"2\"").count(),
            2
        );
        assert_eq!(svg.matches("<circle").count(), 2);
        let png = geoid_core::io::image::read_image(&dir.path().join("f.png")).unwrap();
        let red = png
            .data
            .chunks_exact(3)
            .filter(|p| p[0] > 0.9 && p[1] < 0.1 && p[2] < 0.1)
            .count();
        assert!(red > 100, "{red} red pixels");
    }
}
