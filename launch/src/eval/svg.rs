//! boxplots.svg, in the style of the BiG-CAM paper's Fig. 5: a panel per cell, a box per
//! method (median, quartiles, whiskers to the furthest value within 1.5 IQR, outliers as
//! dots), completion in percent on a shared 0-100 axis. Plain SVG, no script, no link.

use std::fmt::Write as _;

use mrta_common::markup::esc;

use super::rows::Row;
use super::stats;
use super::summary::Summary;

const COLORS: [&str; 8] = [
    "#4e79a7", "#f28e2b", "#59a14f", "#e15759", "#76b7b2", "#b07aa1", "#edc948", "#9c755f",
];

/// A box's five numbers and its outliers.
struct BoxStats {
    q1: f64,
    median: f64,
    q3: f64,
    lo: f64,
    hi: f64,
    outliers: Vec<f64>,
}

fn box_stats(values: &[f64]) -> Option<BoxStats> {
    let mut s = values.to_vec();
    s.sort_by(f64::total_cmp);
    let q1 = stats::quantile(&s, 0.25)?;
    let q3 = stats::quantile(&s, 0.75)?;
    let median = stats::quantile(&s, 0.5)?;
    let (fence_lo, fence_hi) = (q1 - 1.5 * (q3 - q1), q3 + 1.5 * (q3 - q1));
    let inside: Vec<f64> = s
        .iter()
        .copied()
        .filter(|x| (fence_lo..=fence_hi).contains(x))
        .collect();
    Some(BoxStats {
        q1,
        median,
        q3,
        lo: inside.first().copied().unwrap_or(q1),
        hi: inside.last().copied().unwrap_or(q3),
        outliers: s
            .iter()
            .copied()
            .filter(|x| !(fence_lo..=fence_hi).contains(x))
            .collect(),
    })
}

pub fn boxplots(summary: &Summary, rows: &[Row]) -> String {
    let labels: Vec<&str> = summary
        .meta
        .methods
        .iter()
        .map(|m| m.label.as_str())
        .collect();
    let cells: Vec<&str> = summary.cells.iter().map(|c| c.cell.as_str()).collect();
    let m = labels.len().max(1);
    let cols = cells.len().clamp(1, 4);
    let panel_rows = cells.len().div_ceil(cols).max(1);
    let (slot, left, right, top, plot_h) = (26.0, 58.0, 12.0, 34.0, 190.0);
    let longest = labels.iter().map(|l| l.chars().count()).max().unwrap_or(4) as f64;
    let bottom = 24.0 + longest * 5.2;
    let pw = left + right + slot * m as f64;
    let ph = top + plot_h + bottom;
    let (width, height) = (pw * cols as f64, ph * panel_rows as f64 + 30.0);
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0}" height="{height:.0}" viewBox="0 0 {width:.0} {height:.0}" font-family="sans-serif" font-size="11">"#
    );
    let _ = writeln!(
        s,
        r#"<title>Completion rate per cell and method ({})</title>"#,
        esc(&summary.meta.source)
    );
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(
        s,
        r#"<text x="{:.1}" y="18" text-anchor="middle" font-size="13">Completion rate (%) per episode, {} ({} engine)</text>"#,
        width / 2.0,
        esc(&summary.meta.source),
        esc(&summary.meta.engine)
    );
    for (ci, cell) in cells.iter().enumerate() {
        let ox = pw * (ci % cols) as f64;
        let oy = 30.0 + ph * (ci / cols) as f64;
        let y = |v: f64| oy + top + plot_h * (1.0 - v);
        let x0 = ox + left;
        let _ = writeln!(s, r#"<g class="panel">"#);
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle" font-size="12" font-weight="bold">{}</text>"#,
            x0 + slot * m as f64 / 2.0,
            oy + top - 10.0,
            esc(cell)
        );
        for k in 0..=5 {
            let v = k as f64 / 5.0;
            let _ = writeln!(
                s,
                r##"<line x1="{x0:.1}" x2="{:.1}" y1="{:.1}" y2="{:.1}" stroke="#ddd"/><text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"##,
                x0 + slot * m as f64,
                y(v),
                y(v),
                x0 - 4.0,
                y(v) + 4.0,
                k * 20
            );
        }
        let _ = writeln!(
            s,
            r#"<line x1="{x0:.1}" x2="{x0:.1}" y1="{:.1}" y2="{:.1}" stroke="black"/><line x1="{x0:.1}" x2="{:.1}" y1="{:.1}" y2="{:.1}" stroke="black"/>"#,
            y(0.0),
            y(1.0),
            x0 + slot * m as f64,
            y(0.0),
            y(0.0)
        );
        let _ = writeln!(
            s,
            r#"<text transform="translate({:.1},{:.1}) rotate(-90)" text-anchor="middle">completion (%)</text>"#,
            ox + 16.0,
            y(0.5)
        );
        let _ = writeln!(
            s,
            r##"<text x="{:.1}" y="{:.1}" text-anchor="middle" fill="#555">method</text>"##,
            x0 + slot * m as f64 / 2.0,
            ph + oy - 6.0
        );
        for (mi, label) in labels.iter().enumerate() {
            let cx = x0 + slot * (mi as f64 + 0.5);
            let color = COLORS[mi % COLORS.len()];
            let values: Vec<f64> = rows
                .iter()
                .filter(|r| r.cell == *cell && r.method == *label)
                .filter_map(|r| r.outcome.as_ref().ok().map(|m| m.completion_rate))
                .collect();
            let _ = writeln!(
                s,
                r#"<text transform="translate({:.1},{:.1}) rotate(-60)" text-anchor="end">{}</text>"#,
                cx + 3.0,
                y(0.0) + 10.0,
                esc(label)
            );
            let Some(b) = box_stats(&values) else {
                let _ = writeln!(
                    s,
                    r##"<text x="{cx:.1}" y="{:.1}" text-anchor="middle" fill="#999">-</text>"##,
                    y(0.5)
                );
                continue;
            };
            let hw = slot * 0.32;
            let _ = writeln!(
                s,
                r#"<g class="box"><title>{}: n {}, median {:.1} %, q1 {:.1} %, q3 {:.1} %</title><line x1="{cx:.1}" x2="{cx:.1}" y1="{:.1}" y2="{:.1}" stroke="black"/><line x1="{cx:.1}" x2="{cx:.1}" y1="{:.1}" y2="{:.1}" stroke="black"/><line x1="{:.1}" x2="{:.1}" y1="{:.1}" y2="{:.1}" stroke="black"/><line x1="{:.1}" x2="{:.1}" y1="{:.1}" y2="{:.1}" stroke="black"/><rect x="{:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="{color}" fill-opacity="0.75" stroke="black"/><line x1="{:.1}" x2="{:.1}" y1="{:.1}" y2="{:.1}" stroke="black" stroke-width="2"/>"#,
                esc(label),
                values.len(),
                100.0 * b.median,
                100.0 * b.q1,
                100.0 * b.q3,
                y(b.q3),
                y(b.hi),
                y(b.q1),
                y(b.lo),
                cx - hw / 2.0,
                cx + hw / 2.0,
                y(b.hi),
                y(b.hi),
                cx - hw / 2.0,
                cx + hw / 2.0,
                y(b.lo),
                y(b.lo),
                cx - hw,
                y(b.q3),
                2.0 * hw,
                (y(b.q1) - y(b.q3)).max(0.5),
                cx - hw,
                cx + hw,
                y(b.median),
                y(b.median)
            );
            for o in &b.outliers {
                let _ = write!(
                    s,
                    r#"<circle cx="{cx:.1}" cy="{:.1}" r="2" fill="none" stroke="black"/>"#,
                    y(*o)
                );
            }
            let _ = writeln!(s, "</g>");
        }
        let _ = writeln!(s, "</g>");
    }
    s.push_str("</svg>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_stats_put_far_values_outside_the_whiskers() {
        let b = box_stats(&[0.5, 0.52, 0.54, 0.56, 0.58, 0.1]).expect("box");
        assert_eq!(b.outliers, vec![0.1]);
        assert_eq!((b.lo, b.hi), (0.5, 0.58));
        assert!(b.q1 <= b.median && b.median <= b.q3);
        assert!(box_stats(&[]).is_none());
    }
}
