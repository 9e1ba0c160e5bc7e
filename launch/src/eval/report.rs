//! report.md and report.html: the same document rendered twice. The HTML is one file with
//! its style and the box plots inline: it loads nothing.

use super::summary::{CellSummary, Summary};
use mrta_common::markup::{esc, page};

/// A block of the report.
pub enum Block {
    Heading(String),
    Para(String),
    Table(Vec<String>, Vec<Vec<String>>),
    Figure,
}

/// Per-decision seconds the papers report (BiG-CAM paper, Table I, as quoted in README.md and
/// docs/policy.md): (cell, method family, seconds). Cells without a figure show `-`.
const PAPER_PER_DECISION: [(&str, &str, f64); 6] = [
    ("50x6", "BiG-MRTA", 0.004),
    ("250x30", "BiG-MRTA", 0.07),
    ("500x60", "BiG-MRTA", 0.40),
    ("500x120", "BiG-MRTA", 0.90),
    ("50x6", "BiG-CAM", 0.007),
    ("500x120", "BiG-CAM", 0.11),
];

/// Headline completion rates (%) of the CAPAM-TD paper: (cell, method family, percent).
const PAPER_COMPLETION: [(&str, &str, f64); 2] =
    [("500x121", "BIGMRTA", 87.2), ("500x121", "CAPAM-TD", 84.9)];

/// The paper's name for one of our methods, from its policy: the expert is BiG-MRTA, an
/// incentive file named bigcam is BiG-CAM, a capam file is CapAM / CAPAM-TD.
fn family(policy: &str) -> Option<&'static str> {
    let p = policy.to_ascii_lowercase();
    if p == "expert" {
        Some("BiG-MRTA")
    } else if p.contains("residual") {
        // Ours (the residual incentive), no paper's method.
        None
    } else if p.contains("bigcam") && !p.contains("expert-incentive") {
        Some("BiG-CAM")
    } else if p.contains("capam") {
        Some("CAPAM-TD")
    } else {
        None
    }
}

/// `-0.0` as `0.0`, so a zero difference never prints as `-0.00`.
fn unsign_zero(x: f64) -> f64 {
    if x == 0.0 {
        0.0
    } else {
        x
    }
}

/// Three significant digits, plain notation (`0.000123`, `1.23`, `123`).
fn sig3(x: Option<f64>) -> String {
    match x {
        None => "-".into(),
        Some(v) if v == 0.0 || !v.is_finite() => format!("{v}"),
        Some(v) => {
            let decimals = (2 - v.abs().log10().floor() as i64).clamp(0, 12) as usize;
            format!("{v:.decimals$}")
        }
    }
}

fn pct(x: Option<f64>) -> String {
    x.map_or("-".into(), |v| format!("{:.1}", 100.0 * v))
}

fn num(x: Option<f64>, digits: usize) -> String {
    x.map_or("-".into(), |v| format!("{:.digits$}", unsign_zero(v)))
}

fn pval(p: Option<f64>) -> String {
    match p {
        None => "-".into(),
        Some(p) if p < 1e-4 => format!("{p:.1e}"),
        Some(p) => format!("{p:.4}"),
    }
}

/// The reference of the tests shown: the method whose policy is `expert`, else the first.
fn reference(summary: &Summary) -> Option<&str> {
    let m = &summary.meta.methods;
    m.iter()
        .find(|m| m.policy == "expert")
        .or(m.first())
        .map(|m| m.label.as_str())
}

fn completion_table(cell: &CellSummary, summary: &Summary) -> Block {
    let reference = reference(summary).unwrap_or("");
    let header = [
        "method",
        "n",
        "mean %",
        "std",
        "median",
        "q1 - q3",
        "min - max",
        &format!("- {reference} (points)"),
        "paired t",
        "p",
        "Welch t",
        "Welch p",
    ]
    .map(String::from)
    .to_vec();
    let mut rows = Vec::new();
    for m in &summary.meta.methods {
        let Some(d) = cell.methods.get(&m.label) else {
            continue;
        };
        let test = cell.tests.iter().find_map(|t| {
            if t.a == m.label && t.b == reference {
                Some((t.mean_diff, t.t, t.p, t.welch_t, t.welch_p))
            } else if t.b == m.label && t.a == reference {
                // Reverse the sign so the row always reads "this method - reference".
                Some((
                    t.mean_diff.map(|x| -x),
                    t.t.map(|x| -x),
                    t.p,
                    t.welch_t.map(|x| -x),
                    t.welch_p,
                ))
            } else {
                None
            }
        });
        let (diff, t, p, wt, wp) = test.unwrap_or((None, None, None, None, None));
        rows.push(vec![
            m.label.clone(),
            d.n.to_string(),
            pct(d.mean),
            pct(d.std),
            pct(d.median),
            format!("{} - {}", pct(d.q1), pct(d.q3)),
            format!("{} - {}", pct(d.min), pct(d.max)),
            diff.map_or("-".into(), |x| format!("{:+.2}", unsign_zero(100.0 * x))),
            num(t, 2),
            pval(p),
            num(wt, 2),
            pval(wp),
        ]);
    }
    Block::Table(header, rows)
}

fn timing_table(summary: &Summary) -> Block {
    let header = [
        "cell",
        "method",
        "decisions / episode",
        "decision time / episode (s)",
        "per decision (s)",
        "median decision (s)",
        "episode wall (s)",
        "paper, per decision (s)",
    ]
    .map(String::from)
    .to_vec();
    let mut rows = Vec::new();
    for cell in &summary.cells {
        for m in &summary.meta.methods {
            let Some(t) = cell.timing.get(&m.label) else {
                continue;
            };
            let paper = family(&m.policy).and_then(|f| {
                PAPER_PER_DECISION
                    .iter()
                    .find(|(c, pf, _)| *c == cell.cell && *pf == f)
                    .map(|(_, pf, s)| format!("{s} ({pf})"))
            });
            rows.push(vec![
                cell.cell.clone(),
                m.label.clone(),
                num(t.decisions_mean, 1),
                sig3(t.decide_s_total_mean),
                sig3(t.decide_s_per_decision),
                sig3(t.decide_s_median_median),
                sig3(t.episode_s_mean),
                paper.unwrap_or_else(|| "-".into()),
            ]);
        }
    }
    Block::Table(header, rows)
}

/// The gap of every method to the offline optimum, in the cells where `exact` ran.
fn optimality_table(summary: &Summary) -> Option<Block> {
    let mut rows = Vec::new();
    for cell in &summary.cells {
        let Some(o) = &cell.optimality else { continue };
        let exact = format!(
            "{}/{} proven; done {} / bound {}",
            o.proven,
            o.n,
            num(o.tasks_done_mean, 2),
            num(o.bound_mean, 2)
        );
        for m in &summary.meta.methods {
            let Some(g) = o.gaps.get(&m.label) else {
                continue;
            };
            rows.push(vec![
                cell.cell.clone(),
                m.label.clone(),
                g.n.to_string(),
                pct(g.gap),
                pct(g.gap_to_bound),
                g.points
                    .map_or("-".into(), |x| format!("{:+.2}", unsign_zero(100.0 * x))),
                exact.clone(),
            ]);
        }
    }
    (!rows.is_empty()).then(|| {
        Block::Table(
            [
                "cell",
                "method",
                "n",
                "gap to exact's plan (%)",
                "gap to exact's bound (%)",
                "exact - method (points)",
                "exact (mean tasks)",
            ]
            .map(String::from)
            .to_vec(),
            rows,
        )
    })
}

fn headline(summary: &Summary) -> Option<Block> {
    let mut rows = Vec::new();
    for (cell, fam, paper) in PAPER_COMPLETION {
        let Some(c) = summary.cells.iter().find(|c| c.cell == cell) else {
            continue;
        };
        let ours: Vec<String> = summary
            .meta
            .methods
            .iter()
            .filter(|m| {
                family(&m.policy) == Some(fam) || (fam == "BIGMRTA" && m.policy == "expert")
            })
            .filter_map(|m| {
                c.methods
                    .get(&m.label)
                    .map(|d| format!("{} {} % (n {})", m.label, pct(d.mean), d.n))
            })
            .collect();
        rows.push(vec![
            cell.to_string(),
            fam.to_string(),
            format!("{paper:.1}"),
            if ours.is_empty() {
                "-".into()
            } else {
                ours.join("; ")
            },
        ]);
    }
    (!rows.is_empty()).then(|| {
        Block::Table(
            [
                "cell",
                "paper's method",
                "paper (%)",
                "ours: mean completion",
            ]
            .map(String::from)
            .to_vec(),
            rows,
        )
    })
}

pub fn document(summary: &Summary) -> Vec<Block> {
    let meta = &summary.meta;
    let mut doc = vec![Block::Heading("mrta eval report".into())];
    let methods: Vec<String> = meta
        .methods
        .iter()
        .map(|m| format!("`{}` = `{}`", m.label, m.policy))
        .collect();
    doc.push(Block::Para(format!(
        "Source: {}{}; engine {}; up to {} scenarios per cell, sample i with seed {} + i \
         (--seed {}). Methods: {}. Episodes: {}, failed: {}.",
        meta.source,
        meta.preset
            .as_ref()
            .map_or(String::new(), |p| format!(" (preset {p})")),
        meta.engine,
        meta.samples,
        meta.first_seed,
        meta.seed,
        methods.join(", "),
        summary.episodes,
        summary.failed
    )));
    doc.push(Block::Heading("Completion rate".into()));
    doc.push(Block::Para(format!(
        "Tasks done over tasks, percent; std is the sample standard deviation; the test columns \
         compare each method with `{}`: the mean of the paired differences (percentage \
         points) and a paired two-sided t-test over the scenarios both finished, then Welch's \
         unequal-variance t-test (the papers' unpaired test).",
        reference(summary).unwrap_or("-")
    )));
    for cell in &summary.cells {
        doc.push(Block::Para(format!("**{}**", cell.cell)));
        doc.push(completion_table(cell, summary));
    }
    if let Some(b) = optimality_table(summary) {
        doc.push(Block::Heading(
            "Optimality gap (the offline optimum)".into(),
        ));
        doc.push(Block::Para(
            "Method `exact` is `mrta solve`: a centralised, full-information plan (our exact search \
             over task sets, under a time limit per scenario, never worse than the expert; \
             docs/exact.md). Gap = 1 - tasks done / exact's tasks done, averaged over the \
             scenarios both finished (those where exact completes nothing left out): where \
             exact stopped at its time limit this underestimates the gap to the optimum, and \
             the gap to exact's bound overestimates it. The CAPAM-TD paper: BIGMRTA within \
             9.4 % of the optimum (a MINLP with Gurobi, 200-360 s per instance at 25 tasks)."
                .into(),
        ));
        doc.push(b);
    }
    doc.push(Block::Heading(
        "Decision time (the BiG-CAM paper's Table I)".into(),
    ));
    doc.push(Block::Para(
        "Compute spent in decisions, wall clock, as `mrta run` measures it: per episode, then \
         per decision (total over all decisions of the cell). The paper's figures are Python \
         on other hardware: for scale, not like for like."
            .into(),
    ));
    doc.push(timing_table(summary));
    if let Some(b) = headline(summary) {
        doc.push(Block::Heading("The papers' headline numbers".into()));
        doc.push(b);
    }
    let failed: Vec<String> = summary
        .cells
        .iter()
        .flat_map(|c| {
            c.failed
                .iter()
                .map(move |(m, n)| format!("{} {m}: {n}", c.cell))
        })
        .collect();
    if !failed.is_empty() {
        doc.push(Block::Heading("Failed episodes".into()));
        doc.push(Block::Para(format!(
            "{} (their rows in results.csv give the errors).",
            failed.join("; ")
        )));
    }
    doc.push(Block::Heading("Box plots".into()));
    doc.push(Block::Figure);
    doc
}

fn md_cell(text: &str) -> String {
    text.replace('|', "\\|")
}

pub fn markdown(doc: &[Block]) -> String {
    let mut out = String::new();
    let mut first = true;
    for b in doc {
        match b {
            Block::Heading(h) if first => out.push_str(&format!("# {h}\n\n")),
            Block::Heading(h) => out.push_str(&format!("## {h}\n\n")),
            Block::Para(p) => out.push_str(&format!("{p}\n\n")),
            Block::Table(header, rows) => {
                let line = |cells: &[String]| {
                    format!(
                        "| {} |\n",
                        cells
                            .iter()
                            .map(|c| md_cell(c))
                            .collect::<Vec<_>>()
                            .join(" | ")
                    )
                };
                out.push_str(&line(header));
                out.push_str(&format!("|{}\n", "---|".repeat(header.len())));
                for r in rows {
                    out.push_str(&line(r));
                }
                out.push('\n');
            }
            Block::Figure => out.push_str("![Completion per cell and method](boxplots.svg)\n\n"),
        }
        first = false;
    }
    out
}

/// Inline markup of the markdown subset the paragraphs use: `code` and **bold**.
fn inline(text: &str) -> String {
    let mut out = String::new();
    let mut code = false;
    let mut bold = false;
    let escaped = esc(text);
    let mut rest = escaped.as_str();
    while let Some(c) = rest.chars().next() {
        if rest.starts_with("**") {
            out.push_str(if bold { "</strong>" } else { "<strong>" });
            bold = !bold;
            rest = &rest[2..];
            continue;
        }
        if c == '`' {
            out.push_str(if code { "</code>" } else { "<code>" });
            code = !code;
        } else {
            out.push(c);
        }
        rest = &rest[c.len_utf8()..];
    }
    out
}

/// The report's style sheet (inline in the page).
const STYLE: &str = "body { font-family: sans-serif; margin: 2em; max-width: 80em; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; }
th, td { border: 1px solid #bbb; padding: 0.2em 0.6em; text-align: right; }
th:first-child, td:first-child { text-align: left; }
th { background: #eee; }
code { background: #f4f4f4; }
";

pub fn html(doc: &[Block], svg: &str) -> String {
    let mut out = String::new();
    let mut first = true;
    for b in doc {
        match b {
            Block::Heading(h) if first => out.push_str(&format!("<h1>{}</h1>\n", esc(h))),
            Block::Heading(h) => out.push_str(&format!("<h2>{}</h2>\n", esc(h))),
            Block::Para(p) => out.push_str(&format!("<p>{}</p>\n", inline(p))),
            Block::Table(header, rows) => {
                out.push_str("<table>\n<tr>");
                for h in header {
                    out.push_str(&format!("<th>{}</th>", esc(h)));
                }
                out.push_str("</tr>\n");
                for r in rows {
                    out.push_str("<tr>");
                    for c in r {
                        out.push_str(&format!("<td>{}</td>", esc(c)));
                    }
                    out.push_str("</tr>\n");
                }
                out.push_str("</table>\n");
            }
            Block::Figure => {
                out.push_str("<figure>\n");
                // The SVG inline, without its XML namespace line's duplicate: it is one element.
                out.push_str(svg);
                out.push_str("</figure>\n");
            }
        }
        first = false;
    }
    page("mrta eval report", STYLE, &out, None)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_print_without_negative_zero_and_with_three_digits() {
        assert_eq!(num(Some(-0.0), 2), "0.00");
        assert_eq!(sig3(Some(0.000123456)), "0.000123");
        assert_eq!(sig3(Some(2.83456)), "2.83");
        assert_eq!(sig3(Some(163.4)), "163");
        assert_eq!(sig3(None), "-");
        assert_eq!(pval(Some(7.1e-69)), "7.1e-69");
        assert_eq!(
            inline("a `b` **c** <d>"),
            "a <code>b</code> <strong>c</strong> &lt;d&gt;"
        );
    }
}
