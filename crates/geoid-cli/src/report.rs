//! The HTML report of `geoid run`: the consistency table and, per view, the photo next to its
//! unguided and guided maps, as small PNGs in OUT/report/ so the page is self-contained.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use geoid_core::io::image::{read_image, write_png, PngBits};
use geoid_core::io::photos::InputImage;
use geoid_core::io::resample::resize_bicubic;
use geoid_core::map::Map;
use geoid_core::predictions::{Modality, Predictions};

/// Longer side of the thumbnails.
const THUMB: usize = 256;

/// One modality's row of the table: (name, unguided MAD, guided MAD, change in percent).
pub type Row = (String, f64, f64, f64);

fn thumb(map: &Map) -> Map {
    let s = THUMB as f64 / map.width.max(map.height) as f64;
    if s >= 1.0 {
        return map.clone();
    }
    let w = ((map.width as f64 * s).round() as usize).max(1);
    let h = ((map.height as f64 * s).round() as usize).max(1);
    resize_bicubic(map, w, h, true)
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Writes OUT/report.html and its thumbnails.
pub fn write(
    out: &Path,
    images: &[InputImage],
    unguided: &Predictions,
    guided: &Predictions,
    rows: &[Row],
    settings: &str,
) -> Result<()> {
    let dir = out.join("report");
    let mut html = String::new();
    html.push_str(
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>geoid run</title><style>\
         body{font-family:sans-serif;margin:2em;background:#fafafa}table{border-collapse:collapse}\
         td,th{padding:4px 10px;border-bottom:1px solid #ddd;text-align:right}th:first-child,td:first-child{text-align:left}\
         .view{margin:1.5em 0}.maps{display:grid;grid-template-columns:repeat(5,auto);gap:6px;justify-content:start}\
         .maps img{max-width:256px;image-rendering:pixelated}.maps span{font-size:12px;color:#555}</style></head><body>",
    );
    let _ = write!(html, "<h1>geoid run</h1><p>{}</p>", escape(settings));
    html.push_str("<h2>Held-out consistency (MAD, lower is more consistent)</h2><table><tr><th>modality</th><th>unguided</th><th>guided</th><th>change</th></tr>");
    for (m, u, g, change) in rows {
        let _ = write!(
            html,
            "<tr><td>{}</td><td>{u:.5}</td><td>{g:.5}</td><td>{change:+.1}%</td></tr>",
            escape(m)
        );
    }
    html.push_str("</table><h2>Views</h2>");
    for img in images {
        let name = &img.name;
        let photo = read_image(&img.path)?;
        let photo_file = format!("{name}_photo.png");
        write_png(
            &dir.join(&photo_file),
            &thumb(&photo),
            PngBits::Eight,
            false,
        )?;
        let _ = write!(
            html,
            "<div class=\"view\"><h3>{}</h3><div class=\"maps\"><span></span><span>photo</span>\
             <span>albedo</span><span>roughness</span><span>metallic</span>",
            escape(name)
        );
        for (label, preds) in [("unguided", unguided), ("guided", guided)] {
            let _ = write!(html, "<span>{label}</span>");
            if label == "unguided" {
                let _ = write!(html, "<img src=\"report/{photo_file}\" alt=\"photo\">");
            } else {
                html.push_str("<span></span>");
            }
            for m in Modality::ALL {
                let index = preds.views.iter().position(|v| v.name == *name);
                let Some(map) = index.and_then(|k| preds.get(m).and_then(|maps| maps.get(k)))
                else {
                    html.push_str("<span>-</span>");
                    continue;
                };
                let file = format!("{name}_{label}_{}.png", m.name());
                write_png(
                    &dir.join(&file),
                    &thumb(map),
                    PngBits::Eight,
                    m == Modality::Albedo,
                )?;
                let _ = write!(
                    html,
                    "<img src=\"report/{file}\" alt=\"{label} {}\">",
                    m.name()
                );
            }
        }
        html.push_str("</div></div>");
    }
    html.push_str("</body></html>");
    geoid_core::io::atomic::write_bytes_atomic(&out.join("report.html"), html.as_bytes())
        .with_context(|| format!("writing {}", out.join("report.html").display()))
}
