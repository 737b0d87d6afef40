//! The display list as an SVG document (text set in the viewer's monospace font).

use std::fmt::Write as _;

use super::{Anchor, Item, Plot};

impl Plot {
    /// The plot as an SVG document.
    pub fn svg(&self) -> String {
        let mut o = String::new();
        let _ = write!(
            o,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="DejaVu Sans Mono, Menlo, Consolas, monospace">"#,
            w = self.width,
            h = self.height
        );
        o.push('\n');
        let hex = |c: [u8; 3]| format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2]);
        for it in &self.items {
            match it {
                Item::Rect {
                    x,
                    y,
                    w,
                    h,
                    fill,
                    alpha,
                } => {
                    let _ = writeln!(
                        o,
                        r#"<rect x="{x:.2}" y="{y:.2}" width="{w:.2}" height="{h:.2}" fill="{}" fill-opacity="{alpha}"/>"#,
                        hex(*fill)
                    );
                }
                Item::Line {
                    points,
                    width,
                    color,
                    dashed,
                } => {
                    if points.len() < 2 {
                        continue;
                    }
                    let pts: Vec<String> = points
                        .iter()
                        .map(|(x, y)| format!("{x:.2},{y:.2}"))
                        .collect();
                    let dash = if *dashed {
                        r#" stroke-dasharray="6,4""#
                    } else {
                        ""
                    };
                    let _ = writeln!(
                        o,
                        r#"<polyline points="{}" fill="none" stroke="{}" stroke-width="{width}" stroke-linejoin="round"{dash}/>"#,
                        pts.join(" "),
                        hex(*color)
                    );
                }
                Item::Text {
                    x,
                    y,
                    text,
                    scale,
                    anchor,
                    vertical,
                    color,
                } => {
                    let a = match anchor {
                        Anchor::Start => "start",
                        Anchor::Middle => "middle",
                        Anchor::End => "end",
                    };
                    let rot = if *vertical {
                        format!(r#" transform="rotate(-90 {x:.2} {y:.2})""#)
                    } else {
                        String::new()
                    };
                    let _ = writeln!(
                        o,
                        r#"<text x="{x:.2}" y="{y:.2}" font-size="{}" text-anchor="{a}" dominant-baseline="central" fill="{}"{rot}>{}</text>"#,
                        10 * scale,
                        hex(*color),
                        xml_escape(text)
                    );
                }
            }
        }
        o.push_str("</svg>\n");
        o
    }
}

fn xml_escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            c => o.push(c),
        }
    }
    o
}
