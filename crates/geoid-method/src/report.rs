//! The HTML report of `geoid run`: the consistency table and, per view, the photo next to its
//! unguided and guided maps (and, where the truth is known, the true maps and error maps), as
//! small PNGs in OUT/report/ so the page travels with the folder.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use geoid_core::export::materials::{on_image, srgb_encoded};
use geoid_core::io::image::{read_image, write_png, PngBits};
use geoid_core::io::photos::InputImage;
use geoid_core::io::resample::resize_bicubic;
use geoid_core::map::Map;
use geoid_core::predictions::{Modality, Predictions};

/// Longer side of the thumbnails.
const THUMB: usize = 256;

/// One modality's row of the table: (name, unguided MAD, guided MAD, change in percent).
pub type TableRow = (String, f64, f64, f64);

fn thumb(map: &Map) -> Map {
    let s = THUMB as f64 / map.width.max(map.height) as f64;
    if s >= 1.0 {
        return map.clone();
    }
    let w = ((map.width as f64 * s).round() as usize).max(1);
    let h = ((map.height as f64 * s).round() as usize).max(1);
    resize_bicubic(map, w, h, true)
}

/// `s` safe in HTML text and in a double- or single-quoted attribute.
fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
        .replace('\'', "&#39;")
}

/// The passes a view's rows show; `truth` (with `--gt`) adds a truth row and, per pass, a row
/// of its error maps.
pub struct Passes<'a> {
    /// The first-pass predictions.
    pub unguided: &'a Predictions,
    /// The consensus-guided predictions.
    pub guided: &'a Predictions,
    /// The true maps, when known (the rendered scenes' `gt/`).
    pub truth: Option<&'a Predictions>,
}

/// The map of modality `m` of the view named `name`, on the view's photo.
fn on_photo(p: &Predictions, m: Modality, name: &str) -> Option<Map> {
    let k = p.views.iter().position(|v| v.name == name)?;
    let map = p.get(m)?.get(k)?;
    Some(on_image(map, &p.views[k]))
}

/// `|a - b|` averaged over channels, 0 where either is not finite (sky without truth).
fn abs_error(a: &Map, b: &Map) -> Map {
    let c = a.channels;
    let data = a
        .data
        .chunks(c)
        .zip(b.data.chunks(c))
        .map(|(x, y)| {
            let e = x.iter().zip(y).map(|(p, q)| (p - q).abs()).sum::<f32>() / c as f32;
            if e.is_finite() {
                e
            } else {
                0.0
            }
        })
        .collect();
    Map {
        width: a.width,
        height: a.height,
        channels: 1,
        data,
    }
}

/// One row of a view: a label, an optional photo cell and one image (or a dash) per modality.
struct Row<'a> {
    label: &'a str,
    maps: [Option<Map>; 3],
    /// The maps are absolute errors (linear gray), not the modality itself.
    error: bool,
}

/// Writes OUT/report.html and its thumbnails: the table, then per view its photo beside the
/// unguided and guided maps and, with `passes.truth`, the true maps and the per-pass error
/// maps. Every map is first brought onto the view's photo (through its grid map), so rows line
/// up with the photo whatever the prediction grid. Albedo is written sRGB-encoded (how colour
/// is displayed), roughness, metallic and errors linear; thumbnails are named by view index,
/// so no view name reaches a URL, and names are escaped wherever they appear.
pub fn write(
    out: &Path,
    images: &[InputImage],
    passes: &Passes,
    rows: &[TableRow],
    settings: &str,
) -> Result<()> {
    let dir = out.join("report");
    let mut html = String::new();
    html.push_str(
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>geoid run</title><style>\
         body{font-family:sans-serif;margin:2em;background:#fafafa}table{border-collapse:collapse}\
         td,th{padding:4px 10px;border-bottom:1px solid #ddd;text-align:right}th:first-child,td:first-child{text-align:left}\
         .view{margin:1.5em 0}.maps{display:grid;grid-template-columns:repeat(5,auto);gap:6px;justify-content:start;align-items:center}\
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
    html.push_str(
        "</table><h2>Views</h2><p>Albedo is shown sRGB-encoded (as colour is displayed); \
         roughness, metallic and the absolute errors against the truth are linear, 0 black and \
         1 white.</p>",
    );
    for (k, img) in images.iter().enumerate() {
        let name = escape(&img.name);
        let photo = read_image(&img.path)?;
        let photo_file = format!("view{k}_photo.png");
        write_png(
            &dir.join(&photo_file),
            &thumb(&photo),
            PngBits::Eight,
            false,
        )?;
        let _ = write!(
            html,
            "<div class=\"view\"><h3>{name}</h3><div class=\"maps\"><span></span><span>photo</span>\
             <span>albedo</span><span>roughness</span><span>metallic</span>",
        );
        let maps_of = |p: &Predictions| Modality::ALL.map(|m| on_photo(p, m, &img.name));
        let (unguided, guided) = (maps_of(passes.unguided), maps_of(passes.guided));
        let row = |label, maps, error| Row { label, maps, error };
        let truth = passes.truth.map(maps_of);
        let errors = |pass: &[Option<Map>; 3]| -> [Option<Map>; 3] {
            std::array::from_fn(
                |i| match (&pass[i], truth.as_ref().and_then(|t| t[i].as_ref())) {
                    (Some(p), Some(t)) => Some(abs_error(p, t)),
                    _ => None,
                },
            )
        };
        let (eu, eg) = (errors(&unguided), errors(&guided));
        let mut view_rows = vec![
            row("unguided", unguided, false),
            row("guided", guided, false),
        ];
        if let Some(truth) = truth {
            view_rows.push(row("truth", truth, false));
            view_rows.push(row("|unguided - truth|", eu, true));
            view_rows.push(row("|guided - truth|", eg, true));
        }
        for (r, row) in view_rows.iter().enumerate() {
            let _ = write!(html, "<span>{}</span>", escape(row.label));
            if r == 0 {
                let _ = write!(
                    html,
                    "<img src=\"report/{photo_file}\" alt=\"{name} photo\" title=\"{name} photo (sRGB)\">"
                );
            } else {
                html.push_str("<span></span>");
            }
            for (m, map) in Modality::ALL.iter().zip(&row.maps) {
                let Some(map) = map else {
                    html.push_str("<span>-</span>");
                    continue;
                };
                let file = format!("view{k}_row{r}_{}.png", m.name());
                let srgb = !row.error && srgb_encoded(*m);
                write_png(&dir.join(&file), &thumb(map), PngBits::Eight, srgb)?;
                let space = if srgb { "sRGB" } else { "linear" };
                let what = format!("{} {}", escape(row.label), m.name());
                let _ = write!(
                    html,
                    "<img src=\"report/{file}\" alt=\"{name} {what}\" title=\"{name} {what} ({space})\">"
                );
            }
        }
        html.push_str("</div></div>");
    }
    html.push_str("</body></html>");
    geoid_core::io::atomic::write_bytes_atomic(&out.join("report.html"), html.as_bytes())
        .with_context(|| format!("writing {}", out.join("report.html").display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use geoid_core::grid::ViewGrid;

    /// A hostile view name: quotes, markup and an ampersand.
    const NAME: &str = "a\"b<c>&'d";

    /// Predictions of one view named [`NAME`] of a 96x64 photo on a 96x96 grid padded by 16
    /// rows above and below, every value `v`.
    fn constant(v: f32) -> Predictions {
        let grid = ViewGrid {
            name: NAME.into(),
            image_width: 96,
            image_height: 64,
            scale_x: 1.0,
            scale_y: 1.0,
            offset_x: 0.0,
            offset_y: 16.0,
        };
        Predictions {
            views: vec![grid],
            grids_assumed: false,
            maps: Modality::ALL.map(|m| Some(vec![Map::filled(96, 96, m.channels(), v)])),
        }
    }

    /// Writes the report of one hostile-named view with truth into `out` (the photo into
    /// `photos`); the Chromium check (scripts/exports/check-report.sh) loads the same page.
    pub fn hostile_report(out: &Path, photos: &Path) -> Result<()> {
        let photo = photos.join(format!("{NAME}.png"));
        write_png(&photo, &Map::filled(96, 64, 3, 0.5), PngBits::Eight, false)?;
        let images = [InputImage {
            name: NAME.into(),
            path: photo,
        }];
        let (u, g, t) = (constant(0.2), constant(0.25), constant(0.5));
        let passes = Passes {
            unguided: &u,
            guided: &g,
            truth: Some(&t),
        };
        let rows = [("albedo".to_string(), 0.1, 0.05, -50.0)];
        write(out, &images, &passes, &rows, "settings <&>")
    }

    #[test]
    fn truth_rows_error_maps_and_escaped_names() {
        let dir = tempfile::tempdir().unwrap();
        let out = std::env::var_os("GEOID_REPORT_OUT")
            .map(std::path::PathBuf::from)
            .unwrap_or_else(|| dir.path().join("out"));
        hostile_report(&out, dir.path()).unwrap();
        let html = std::fs::read_to_string(out.join("report.html")).unwrap();
        assert!(!html.contains(NAME), "raw name in the page");
        let escaped = "a&quot;b&lt;c&gt;&amp;&#39;d";
        assert!(html.contains(&format!("<h3>{escaped}</h3>")));
        assert!(html.contains("settings &lt;&amp;&gt;"));
        // Every image the page names exists: the photo and 5 rows of 3 maps.
        let srcs: Vec<&str> = html
            .split("src=\"")
            .skip(1)
            .map(|s| &s[..s.find('"').unwrap()])
            .collect();
        assert_eq!(srcs.len(), 16);
        for s in &srcs {
            assert!(out.join(s).is_file(), "{s}");
        }
        assert!(html.contains(&format!("alt=\"{escaped} |guided - truth| albedo\"")));
        // Each map is on the photo (96x64, not the 96x96 grid); the guided albedo error is
        // |0.25 - 0.5| = 0.25, linear: round(63.75) = 64.
        let err = read_image(&out.join("report/view0_row4_albedo.png")).unwrap();
        assert_eq!((err.width, err.height, err.channels), (96, 64, 1));
        assert!(
            err.data.iter().all(|&v| v == 64.0 / 255.0),
            "{:?}",
            err.data
        );
        // Albedo sRGB-encoded for display: 0.25 linear -> 0.537 -> 137; roughness linear: 64.
        let albedo = read_image(&out.join("report/view0_row1_albedo.png")).unwrap();
        assert_eq!(albedo.pixel(0, 0), [137.0 / 255.0; 3]);
        let rough = read_image(&out.join("report/view0_row1_roughness.png")).unwrap();
        assert_eq!(rough.pixel(0, 0), [64.0 / 255.0]);
        assert!(html.contains("(sRGB)") && html.contains("(linear)"));
    }
}
