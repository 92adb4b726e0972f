//! Small HTML and SVG building blocks of the printable reports: escaping, number formatting,
//! tables, and line/quiver plots drawn as inline SVG (no script, no external file, so that the
//! page prints to PDF from any browser exactly as it shows).

use std::fmt::Write;

/// Escapes text for HTML element content and attribute values.
pub fn esc(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// `v` with `decimals` decimals, `–` where absent or not finite.
pub fn num(v: Option<f64>, decimals: usize) -> String {
    match v {
        Some(v) if v.is_finite() => format!("{v:.decimals$}"),
        _ => "–".to_string(),
    }
}

/// The page around `body`: print-friendly styles, the title, and a `data-report` marker the
/// tests look for.
pub fn page(title: &str, kind: &str, body: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <meta name=\"viewport\" content=\"width=device-width\">\
         <title>{title}</title><style>{STYLE}</style></head>\
         <body data-report=\"{kind}\">{body}\
         <footer>dgcal {version} · generated {now} UTC · print this page to PDF from the browser \
         (Ctrl+P)</footer></body></html>",
        title = esc(title),
        version = env!("CARGO_PKG_VERSION"),
        now = chrono::Utc::now().format("%Y-%m-%d %H:%M"),
    )
}

const STYLE: &str = "body{font:13px/1.4 system-ui,sans-serif;margin:2em;color:#111;max-width:60em}\
h1{font-size:20px;margin:0 0 .2em}h2{font-size:15px;margin:1.4em 0 .4em;border-bottom:1px solid #999}\
table{border-collapse:collapse;margin:.3em 0}th,td{border:1px solid #bbb;padding:2px 6px;\
text-align:right;font-variant-numeric:tabular-nums}th{background:#eee}td.l,th.l{text-align:left}\
.warn{color:#a40000}.ok{color:#06600d}.muted{color:#666}svg{display:block;margin:.4em 0}\
footer{margin-top:2em;color:#666;font-size:11px}@media print{body{margin:0}h2{break-after:avoid}\
table,svg{break-inside:avoid}}";

/// A table: header cells, then rows; the first column is left-aligned (a name).
pub fn table(id: &str, header: &[&str], rows: &[Vec<String>]) -> String {
    let mut out = format!("<table id=\"{}\"><tr>", esc(id));
    for (i, h) in header.iter().enumerate() {
        let class = if i == 0 { " class=\"l\"" } else { "" };
        let _ = write!(out, "<th{class}>{}</th>", esc(h));
    }
    out.push_str("</tr>");
    for row in rows {
        out.push_str("<tr>");
        for (i, cell) in row.iter().enumerate() {
            let class = if i == 0 { " class=\"l\"" } else { "" };
            // Cells are escaped by the caller where they hold text: some carry markup.
            let _ = write!(out, "<td{class}>{cell}</td>");
        }
        out.push_str("</tr>");
    }
    out.push_str("</table>");
    out
}

/// One series of a line plot: (x, y) points, optional ±band per point, and how to draw it.
pub struct Series<'a> {
    pub name: &'a str,
    pub points: Vec<(f64, f64)>,
    pub band: Option<Vec<(f64, f64, f64)>>,
    pub colour: &'a str,
    /// Points drawn hollow (excluded days).
    pub hollow: Vec<bool>,
}

/// A line plot with labelled axes (`x_label`, `y_label` carry the units) as inline SVG.
pub fn line_plot(
    id: &str,
    title: &str,
    x_label: &str,
    y_label: &str,
    x_ticks: &[(f64, String)],
    series: &[Series<'_>],
) -> String {
    let (w, h, left, right, top, bottom) = (720.0, 220.0, 70.0, 12.0, 22.0, 38.0);
    let mut xs: Vec<f64> = Vec::new();
    let mut ys: Vec<f64> = Vec::new();
    for s in series {
        xs.extend(s.points.iter().map(|p| p.0));
        ys.extend(s.points.iter().map(|p| p.1));
        if let Some(band) = &s.band {
            ys.extend(band.iter().flat_map(|b| [b.1, b.2]));
        }
    }
    let range = |v: &[f64]| {
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if !lo.is_finite() {
            (0.0, 1.0)
        } else if hi - lo < 1e-12 {
            (lo - 0.5, hi + 0.5)
        } else {
            let pad = (hi - lo) * 0.06;
            (lo - pad, hi + pad)
        }
    };
    let (x0, x1) = range(&xs);
    let (y0, y1) = range(&ys);
    let px = |x: f64| left + (x - x0) / (x1 - x0) * (w - left - right);
    let py = |y: f64| top + (y1 - y) / (y1 - y0) * (h - top - bottom);
    let points: usize = series.iter().map(|s| s.points.len()).sum();
    let mut out = format!(
        "<svg id=\"{}\" data-points=\"{points}\" width=\"{w}\" height=\"{h}\" \
         viewBox=\"0 0 {w} {h}\" xmlns=\"http://www.w3.org/2000/svg\" font-size=\"11\">\
         <text x=\"{left}\" y=\"14\" font-weight=\"bold\">{}</text>",
        esc(id),
        esc(title)
    );
    let _ = write!(
        out,
        "<rect x=\"{left}\" y=\"{top}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#999\"/>",
        w - left - right,
        h - top - bottom
    );
    for k in 0..=4 {
        let y = y0 + (y1 - y0) * f64::from(k) / 4.0;
        let _ = write!(
            out,
            "<text x=\"{}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>\
             <line x1=\"{left}\" x2=\"{}\" y1=\"{:.1}\" y2=\"{:.1}\" stroke=\"#eee\"/>",
            left - 4.0,
            py(y) + 4.0,
            esc(&tick(y, y1 - y0)),
            w - right,
            py(y),
            py(y)
        );
    }
    for (x, label) in x_ticks {
        let _ = write!(
            out,
            "<text x=\"{:.1}\" y=\"{}\" text-anchor=\"middle\">{}</text>",
            px(*x),
            h - bottom + 14.0,
            esc(label)
        );
    }
    let _ = write!(
        out,
        "<text x=\"{:.1}\" y=\"{}\" text-anchor=\"middle\">{}</text>\
         <text transform=\"translate(12,{:.1}) rotate(-90)\" text-anchor=\"middle\">{}</text>",
        left + (w - left - right) / 2.0,
        h - 4.0,
        esc(x_label),
        top + (h - top - bottom) / 2.0,
        esc(y_label)
    );
    for s in series {
        if let Some(band) = &s.band
            && !band.is_empty()
        {
            let mut d = String::new();
            for (i, (x, lo, _)) in band.iter().enumerate() {
                let _ = write!(
                    d,
                    "{}{:.1},{:.1} ",
                    if i == 0 { "M" } else { "L" },
                    px(*x),
                    py(*lo)
                );
            }
            for (x, _, hi) in band.iter().rev() {
                let _ = write!(d, "L{:.1},{:.1} ", px(*x), py(*hi));
            }
            let _ = write!(
                out,
                "<path d=\"{d}Z\" fill=\"{}\" fill-opacity=\"0.15\" stroke=\"none\"/>",
                s.colour
            );
        }
        if s.points.len() > 1 {
            let mut d = String::new();
            for (i, (x, y)) in s.points.iter().enumerate() {
                let _ = write!(
                    d,
                    "{}{:.1},{:.1} ",
                    if i == 0 { "M" } else { "L" },
                    px(*x),
                    py(*y)
                );
            }
            let _ = write!(
                out,
                "<path d=\"{d}\" fill=\"none\" stroke=\"{}\" stroke-width=\"1\"/>",
                s.colour
            );
        }
        for (i, (x, y)) in s.points.iter().enumerate() {
            let hollow = s.hollow.get(i).copied().unwrap_or(false);
            let _ = write!(
                out,
                "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"2.5\" fill=\"{}\" stroke=\"{}\"/>",
                px(*x),
                py(*y),
                if hollow { "white" } else { s.colour },
                s.colour
            );
        }
    }
    // The legend, with what each series is.
    let mut lx = left + 8.0;
    for s in series {
        let _ = write!(
            out,
            "<rect x=\"{lx:.1}\" y=\"{}\" width=\"10\" height=\"3\" fill=\"{}\"/>\
             <text x=\"{:.1}\" y=\"{}\">{}</text>",
            top + 6.0,
            s.colour,
            lx + 14.0,
            top + 10.0,
            esc(s.name)
        );
        lx += 24.0 + 6.5 * s.name.chars().count() as f64;
    }
    out.push_str("</svg>");
    out
}

/// A tick label with as many decimals as the span needs.
fn tick(v: f64, span: f64) -> String {
    let decimals = if span > 0.0 {
        (2.0 - span.log10().floor()).clamp(0.0, 8.0) as usize
    } else {
        3
    };
    format!("{v:.decimals$}")
}

/// The image deformation (seed paper figure 1) as arrows on the grid: scaled so that the
/// largest is a tenth of the format.
pub fn quiver(
    id: &str,
    x_mm: &[f64],
    y_mm: &[f64],
    dx_um: &[Vec<f64>],
    dy_um: &[Vec<f64>],
    max_um: f64,
) -> String {
    let size = 320.0;
    let half = x_mm
        .iter()
        .chain(y_mm)
        .fold(1e-9_f64, |m, v| m.max(v.abs()))
        * 1.1;
    let p = |v: f64| size / 2.0 + v / half * (size / 2.0);
    let scale = if max_um > 0.0 {
        0.1 * 2.0 * half / max_um
    } else {
        0.0
    };
    let mut arrows = 0;
    let mut out = format!(
        "<svg id=\"{}\" width=\"{size}\" height=\"{}\" viewBox=\"0 0 {size} {}\" \
         xmlns=\"http://www.w3.org/2000/svg\" font-size=\"11\">\
         <rect x=\"0\" y=\"0\" width=\"{size}\" height=\"{size}\" fill=\"none\" stroke=\"#999\"/>",
        esc(id),
        size + 30.0,
        size + 30.0
    );
    for (i, y) in y_mm.iter().enumerate() {
        for (j, x) in x_mm.iter().enumerate() {
            let (Some(dx), Some(dy)) = (
                dx_um.get(i).and_then(|r| r.get(j)),
                dy_um.get(i).and_then(|r| r.get(j)),
            ) else {
                continue;
            };
            arrows += 1;
            let (x0, y0) = (p(*x), size - p(*y));
            let (x1, y1) = (p(x + dx * scale), size - p(y + dy * scale));
            let _ = write!(
                out,
                "<line x1=\"{x0:.1}\" y1=\"{y0:.1}\" x2=\"{x1:.1}\" y2=\"{y1:.1}\" stroke=\"#1f5fa8\"/>\
                 <circle cx=\"{x0:.1}\" cy=\"{y0:.1}\" r=\"1.2\" fill=\"#1f5fa8\"/>"
            );
        }
    }
    let _ = write!(
        out,
        "<text x=\"4\" y=\"{}\">image format (mm); largest deformation {} µm</text></svg>",
        size + 18.0,
        num(Some(max_um), 2)
    );
    out.replacen("<svg ", &format!("<svg data-arrows=\"{arrows}\" "), 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_and_counts() {
        assert_eq!(
            esc("<a href=\"x\">&'"),
            "&lt;a href=&quot;x&quot;&gt;&amp;&#39;"
        );
        assert_eq!(num(Some(1.23456), 3), "1.235");
        assert_eq!(num(None, 3), "–");
        assert_eq!(num(Some(f64::NAN), 3), "–");
        let svg = line_plot(
            "p",
            "t",
            "day",
            "κ (gon)",
            &[],
            &[Series {
                name: "κ",
                points: vec![(0.0, 1.0), (1.0, 2.0)],
                band: None,
                colour: "#000",
                hollow: vec![false, true],
            }],
        );
        assert!(svg.contains("data-points=\"2\"") && svg.contains("κ (gon)"));
        let q = quiver(
            "q",
            &[-1.0, 1.0],
            &[0.0],
            &[vec![1.0, 2.0]],
            &[vec![0.0, 0.0]],
            2.0,
        );
        assert!(q.contains("data-arrows=\"2\""), "{q}");
    }
}
