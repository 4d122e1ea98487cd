//! A self-contained HTML report page: a summary, a sortable table, cumulative error curves (inline
//! SVG) and interactive 3D views of shapes in per-vertex colours (a small WebGL viewer, inline;
//! the shapes inline as base64), each view with a static picture beside it as the fallback where
//! scripts or WebGL are unavailable. Nothing is fetched when the page is viewed.
//!
//! Test hooks in the address's fragment: `#sort=KEY` (or `KEY-desc`) sorts the table by the
//! column whose key is `KEY` as a click on its header does; `#view=I` shows only view I, filling
//! the window. The page counts script errors in `body[data-errors]`, and each viewer's canvas
//! says how it drew in `data-drawn` (`webgl`, or `none` when it fell back to the picture).
use base64::Engine as _;
use serde::Serialize;
use tm_geom::Point;

/// A table column: its key (for `#sort=`), its header.
#[derive(Debug, Clone)]
pub struct Column {
    /// Key.
    pub key: String,
    /// Header text.
    pub label: String,
}

/// A table cell: its text and the number it sorts by (text order when `None`).
#[derive(Debug, Clone)]
pub struct Cell {
    /// Shown text.
    pub text: String,
    /// Sort value.
    pub value: Option<f64>,
}

impl Cell {
    /// A number shown with `decimals` decimals (a dash when not finite, sorted last).
    pub fn number(v: f64, decimals: usize) -> Cell {
        if v.is_finite() {
            Cell { text: format!("{v:.decimals$}"), value: Some(v) }
        } else {
            Cell { text: "—".into(), value: None }
        }
    }

    /// Text.
    pub fn text(t: impl Into<String>) -> Cell {
        Cell { text: t.into(), value: None }
    }
}

/// A table row; a flagged row is highlighted (a doubtful pair).
#[derive(Debug, Clone)]
pub struct Row {
    /// Cells, one per column.
    pub cells: Vec<Cell>,
    /// Highlighted.
    pub flagged: bool,
}

/// One cumulative error curve.
#[derive(Debug, Clone)]
pub struct Curve {
    /// Legend.
    pub label: String,
    /// Every point's error.
    pub errors: Vec<f32>,
}

/// A shape in a 3D view: points, faces (empty: drawn as points), a colour per point.
#[derive(Debug, Clone)]
pub struct Shape3d {
    /// Caption.
    pub label: String,
    /// Points `[n]`.
    pub points: Vec<Point>,
    /// Triangles.
    pub faces: Vec<[u32; 3]>,
    /// Colour per point `[n]`.
    pub colors: Vec<[u8; 3]>,
}

/// A 3D view: shapes side by side, turned together; `picture` (a file beside the page) is the
/// static fallback.
#[derive(Debug, Clone)]
pub struct View3d {
    /// Heading.
    pub title: String,
    /// Fallback picture, relative to the page.
    pub picture: Option<String>,
    /// Shapes (none: the picture only).
    pub shapes: Vec<Shape3d>,
}

/// A report page.
#[derive(Debug, Clone, Default)]
pub struct Page {
    /// Title.
    pub title: String,
    /// Paragraphs under the title (plain text).
    pub intro: Vec<String>,
    /// Summary lines (name, value).
    pub summary: Vec<(String, String)>,
    /// Table columns.
    pub columns: Vec<Column>,
    /// Table rows.
    pub rows: Vec<Row>,
    /// Curves on one plot.
    pub curves: Vec<Curve>,
    /// The curves' largest error (x axis).
    pub max_error: f32,
    /// 3D views.
    pub views: Vec<View3d>,
}

/// HTML-escapes text.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            _ => out.push(c),
        }
    }
    out
}

const COLOURS: [&str; 8] = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf"];

/// The curves as an SVG plot: the fraction of points whose error is at most x.
fn curves_svg(curves: &[Curve], max_error: f32) -> String {
    let (w, h, left, bottom, top, right) = (640.0f32, 360.0f32, 56.0f32, 40.0f32, 16.0f32, 16.0f32);
    let (pw, ph) = (w - left - right, h - top - bottom);
    let max = if max_error > 0.0 { max_error } else { 0.25 };
    let mut s = format!(r#"<svg class="curve" viewBox="0 0 {w} {h}" role="img" aria-label="cumulative geodesic error">"#);
    s.push_str(&format!(r##"<rect x="{left}" y="{top}" width="{pw}" height="{ph}" fill="#fff" stroke="#999"/>"##));
    for t in 0..=5 {
        let f = t as f32 / 5.0;
        let (x, y) = (left + f * pw, top + ph - f * ph);
        s.push_str(&format!(
            r##"<line x1="{x}" y1="{top}" x2="{x}" y2="{}" stroke="#eee"/><text x="{x}" y="{}" text-anchor="middle">{:.2}</text>"##,
            top + ph,
            h - bottom + 16.0,
            f * max
        ));
        s.push_str(&format!(
            r##"<line x1="{left}" y1="{y}" x2="{}" y2="{y}" stroke="#eee"/><text x="{}" y="{}" text-anchor="end">{:.0}%</text>"##,
            left + pw,
            left - 6.0,
            y + 4.0,
            f * 100.0
        ));
    }
    s.push_str(&format!(
        r#"<text x="{}" y="{}" text-anchor="middle">geodesic error</text><text x="14" y="{}" text-anchor="middle" transform="rotate(-90 14 {})">points within</text>"#,
        left + pw / 2.0,
        h - 4.0,
        top + ph / 2.0,
        top + ph / 2.0
    ));
    for (c, curve) in curves.iter().enumerate() {
        let mut e: Vec<f32> = curve.errors.iter().copied().filter(|v| v.is_finite()).collect();
        e.sort_by(f32::total_cmp);
        if e.is_empty() {
            continue;
        }
        let pts: Vec<String> = (0..=100)
            .map(|t| {
                let x = max * t as f32 / 100.0;
                let frac = e.partition_point(|&v| v <= x) as f32 / e.len() as f32;
                format!("{:.1},{:.1}", left + pw * t as f32 / 100.0, top + ph - frac * ph)
            })
            .collect();
        let colour = COLOURS[c % COLOURS.len()];
        s.push_str(&format!(r#"<polyline fill="none" stroke="{colour}" stroke-width="2" points="{}"/>"#, pts.join(" ")));
        s.push_str(&format!(
            r#"<rect x="{}" y="{}" width="12" height="3" fill="{colour}"/><text x="{}" y="{}">{}</text>"#,
            left + pw - 200.0,
            top + ph - 20.0 - 16.0 * (curves.len() - 1 - c) as f32,
            left + pw - 184.0,
            top + ph - 16.0 - 16.0 * (curves.len() - 1 - c) as f32,
            escape(&curve.label)
        ));
    }
    s.push_str("</svg>");
    s
}

#[derive(Serialize)]
struct ShapeData<'a> {
    label: &'a str,
    /// Positions, f32 little-endian, base64.
    p: String,
    /// Triangles, u32 little-endian, base64 (empty: a cloud).
    f: String,
    /// Colours, u8 RGB, base64.
    c: String,
}

fn b64(bytes: &[u8]) -> String {
    base64::engine::general_purpose::STANDARD.encode(bytes)
}

fn shape_json(s: &Shape3d) -> ShapeData<'_> {
    let p: Vec<u8> = s.points.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
    let f: Vec<u8> = s.faces.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
    let c: Vec<u8> = (0..s.points.len()).flat_map(|i| s.colors.get(i).copied().unwrap_or([160, 160, 160])).collect();
    ShapeData { label: &s.label, p: b64(&p), f: b64(&f), c: b64(&c) }
}

/// The page as one HTML document.
pub fn render(page: &Page) -> String {
    let mut h = String::new();
    h.push_str("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">");
    h.push_str("<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">");
    h.push_str(&format!(
        "<title>{}</title><style>{}</style></head><body data-errors=\"0\">",
        escape(&page.title),
        include_str!("report.css")
    ));
    h.push_str(&format!("<header><h1>{}</h1>", escape(&page.title)));
    for p in &page.intro {
        h.push_str(&format!("<p>{}</p>", escape(p)));
    }
    h.push_str("<pre id=\"errors\" hidden></pre></header>");
    if !page.summary.is_empty() {
        h.push_str("<section><h2>Summary</h2><table class=\"summary\"><tbody>");
        for (k, v) in &page.summary {
            h.push_str(&format!("<tr><th scope=\"row\">{}</th><td>{}</td></tr>", escape(k), escape(v)));
        }
        h.push_str("</tbody></table></section>");
    }
    if !page.curves.is_empty() {
        h.push_str(&format!("<section><h2>Cumulative error</h2>{}</section>", curves_svg(&page.curves, page.max_error)));
    }
    if !page.columns.is_empty() {
        h.push_str(
            "<section><h2>Per pair</h2><p class=\"hint\">Click a header to sort.</p><table class=\"sortable\" id=\"rows\"><thead><tr>",
        );
        for c in &page.columns {
            h.push_str(&format!("<th data-key=\"{}\" aria-sort=\"none\">{}</th>", escape(&c.key), escape(&c.label)));
        }
        h.push_str("</tr></thead><tbody>");
        for r in &page.rows {
            h.push_str(if r.flagged { "<tr class=\"flagged\">" } else { "<tr>" });
            for c in &r.cells {
                match c.value {
                    Some(v) => h.push_str(&format!("<td data-v=\"{v}\">{}</td>", escape(&c.text))),
                    None => h.push_str(&format!("<td>{}</td>", escape(&c.text))),
                }
            }
            h.push_str("</tr>");
        }
        h.push_str("</tbody></table></section>");
    }
    for (i, v) in page.views.iter().enumerate() {
        h.push_str(&format!("<section class=\"view\" id=\"view-{i}\"><h2>{}</h2>", escape(&v.title)));
        if !v.shapes.is_empty() {
            let labels: Vec<String> = v.shapes.iter().map(|s| escape(&s.label)).collect();
            h.push_str(&format!(
                "<p class=\"hint\">{} — drag to turn, wheel to zoom, double-click to reset.</p><canvas data-view=\"{i}\" data-drawn=\"\"></canvas>",
                labels.join(" · ")
            ));
            let data: Vec<ShapeData> = v.shapes.iter().map(shape_json).collect();
            let json = serde_json::to_string(&data).expect("shape data serialises").replace("</", "<\\/");
            h.push_str(&format!("<script type=\"application/json\" id=\"view-data-{i}\">{json}</script>"));
        }
        if let Some(pic) = &v.picture {
            let hidden = if v.shapes.is_empty() { "" } else { " hidden" };
            h.push_str(&format!("<figure class=\"fallback\"{hidden}><img src=\"{}\" alt=\"{}\"></figure>", escape(pic), escape(&v.title)));
            h.push_str(&format!("<p class=\"hint\"><a href=\"{}\">static picture</a></p>", escape(pic)));
        }
        h.push_str("</section>");
    }
    h.push_str(&format!("<script>{}</script></body></html>\n", include_str!("report.js")));
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    fn page() -> Page {
        Page {
            title: "A <report>".into(),
            intro: vec!["x & y".into()],
            summary: vec![("pairs".into(), "2".into())],
            columns: vec![Column { key: "pair".into(), label: "pair".into() }, Column { key: "error".into(), label: "error".into() }],
            rows: vec![
                Row { cells: vec![Cell::text("000"), Cell::number(0.5, 3)], flagged: false },
                Row { cells: vec![Cell::text("001"), Cell::number(f64::NAN, 3)], flagged: true },
            ],
            curves: vec![Curve { label: "nn".into(), errors: vec![0.0, 0.1, 0.2] }],
            max_error: 0.25,
            views: vec![View3d {
                title: "pair 000".into(),
                picture: Some("pair_000.png".into()),
                shapes: vec![Shape3d {
                    label: "B </script>".into(),
                    points: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
                    faces: vec![[0, 1, 2]],
                    colors: vec![[255, 0, 0]; 3],
                }],
            }],
        }
    }

    #[test]
    fn text_is_escaped_and_data_cannot_close_its_script() {
        let h = render(&page());
        assert!(h.contains("A &lt;report&gt;") && h.contains("x &amp; y"));
        assert!(!h.contains("B </script>"), "a label cannot end the data block");
        assert_eq!(h.matches("<script").count(), h.matches("</script>").count());
        assert!(h.contains("<td data-v=\"0.5\">0.500</td>") && h.contains("<tr class=\"flagged\"><td>001</td><td>—</td>"));
        assert!(!h.contains("http://") && !h.contains("https://"), "nothing is fetched when the page is viewed");
    }

    #[test]
    fn shapes_are_embedded_byte_for_byte() {
        let p = page();
        let d = shape_json(&p.views[0].shapes[0]);
        let engine = base64::engine::general_purpose::STANDARD;
        let pos = engine.decode(d.p).unwrap();
        let back: Vec<f32> = pos.chunks(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
        assert_eq!(back, vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
        assert_eq!(engine.decode(d.f).unwrap(), [0u32, 1, 2].iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>());
        assert_eq!(engine.decode(d.c).unwrap(), vec![255, 0, 0, 255, 0, 0, 255, 0, 0]);
    }

    #[test]
    fn the_curve_rises_to_every_point() {
        let svg = curves_svg(&[Curve { label: "m".into(), errors: vec![0.0, 0.1, 0.2, 0.3] }], 0.25);
        // At x = 0.25 three of four points are within: 75 % of the plot's height.
        let pts = svg.split("points=\"").nth(1).unwrap().split('"').next().unwrap();
        let last = pts.split(' ').next_back().unwrap();
        let y: f32 = last.split(',').nth(1).unwrap().parse().unwrap();
        let (top, ph) = (16.0, 360.0 - 40.0 - 16.0);
        assert!((y - (top + ph * 0.25)).abs() < 0.2, "{last}");
    }
}
