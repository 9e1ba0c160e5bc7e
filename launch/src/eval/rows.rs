//! results.csv: one row per episode, written whole and flushed, read back for `--resume`.
//! A file written before the `bound` column existed (11 columns) is read as well.

use std::fmt::Write as _;

use super::episode::Measured;

/// The columns, in order. The ten columns come first, exactly; `error` follows: empty
/// for a finished episode, the error chain (one line) for a failed one, whose measured
/// columns are empty; then `bound`: the offline optimum's upper bound on tasks done (method
/// `exact` only, empty otherwise).
pub const COLUMNS: [&str; 12] = [
    "cell",
    "scenario",
    "method",
    "completion_rate",
    "tasks_done",
    "tasks_total",
    "decisions",
    "decide_s_total",
    "decide_s_median",
    "episode_s",
    "error",
    "bound",
];

/// The columns before `bound` was added.
const OLD_COLUMNS: usize = 11;

/// One episode's row.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    pub cell: String,
    pub scenario: String,
    pub method: String,
    pub outcome: Result<Measured, String>,
}

/// The header line, with its line break.
pub fn header() -> String {
    format!("{}\n", COLUMNS.join(","))
}

/// A field, quoted (RFC 4180) when it holds a comma or a quote.
fn field(out: &mut String, text: &str) {
    if text.contains([',', '"']) {
        out.push('"');
        out.push_str(&text.replace('"', "\"\""));
        out.push('"');
    } else {
        out.push_str(text);
    }
}

/// A float as its shortest round-trip text (parsing it gives the same bits); NaN as empty.
fn float(x: f64) -> String {
    if x.is_nan() {
        String::new()
    } else {
        format!("{x}")
    }
}

impl Row {
    /// The row as one CSV line, with its line break. Fields never hold a line break.
    pub fn line(&self) -> String {
        let mut out = String::new();
        for (i, text) in [&self.cell, &self.scenario, &self.method]
            .iter()
            .enumerate()
        {
            if i > 0 {
                out.push(',');
            }
            field(&mut out, text);
        }
        match &self.outcome {
            Ok(m) => {
                let _ = write!(
                    out,
                    ",{},{},{},{},{},{},{},",
                    float(m.completion_rate),
                    m.tasks_done,
                    m.tasks_total,
                    m.decisions,
                    float(m.decide_s_total),
                    float(m.decide_s_median),
                    float(m.episode_s),
                );
            }
            Err(e) => {
                out.push_str(",,,,,,,,");
                field(&mut out, &e.replace(['\n', '\r'], " "));
            }
        }
        out.push(',');
        if let Ok(Measured { bound: Some(b), .. }) = &self.outcome {
            let _ = write!(out, "{b}");
        }
        out.push('\n');
        out
    }

    /// Parses one line (without its line break) written by [`Row::line`].
    pub fn parse(line: &str) -> Result<Row, String> {
        let f = split(line)?;
        if f.len() != COLUMNS.len() && f.len() != OLD_COLUMNS {
            return Err(format!(
                "{} fields, expected {} ({})",
                f.len(),
                COLUMNS.len(),
                COLUMNS.join(",")
            ));
        }
        let outcome = if f[10].is_empty() {
            let num = |i: usize| -> Result<f64, String> {
                if i == 8 && f[i].is_empty() {
                    return Ok(f64::NAN);
                }
                f[i].parse()
                    .map_err(|_| format!("column {}: {:?} is not a number", COLUMNS[i], f[i]))
            };
            let int = |i: usize| -> Result<u64, String> {
                f[i].parse()
                    .map_err(|_| format!("column {}: {:?} is not a whole number", COLUMNS[i], f[i]))
            };
            Ok(Measured {
                completion_rate: num(3)?,
                tasks_done: int(4)?,
                tasks_total: int(5)?,
                decisions: int(6)?,
                decide_s_total: num(7)?,
                decide_s_median: num(8)?,
                episode_s: num(9)?,
                bound: match f.get(11).map(String::as_str) {
                    None | Some("") => None,
                    Some(b) => Some(
                        b.parse()
                            .map_err(|_| format!("column bound: {b:?} is not a whole number"))?,
                    ),
                },
            })
        } else {
            Err(f[10].clone())
        };
        Ok(Row {
            cell: f[0].clone(),
            scenario: f[1].clone(),
            method: f[2].clone(),
            outcome,
        })
    }
}

/// Splits a CSV line into fields (quotes as RFC 4180).
fn split(line: &str) -> Result<Vec<String>, String> {
    let mut fields = Vec::new();
    let mut cur = String::new();
    let mut chars = line.chars().peekable();
    let mut quoted = false;
    let mut at_start = true;
    while let Some(c) = chars.next() {
        if quoted {
            if c == '"' {
                if chars.peek() == Some(&'"') {
                    chars.next();
                    cur.push('"');
                } else {
                    quoted = false;
                }
            } else {
                cur.push(c);
            }
        } else if c == '"' && at_start {
            quoted = true;
            at_start = false;
        } else if c == ',' {
            fields.push(std::mem::take(&mut cur));
            at_start = true;
        } else {
            cur.push(c);
            at_start = false;
        }
    }
    if quoted {
        return Err("a quoted field is not closed".into());
    }
    fields.push(cur);
    Ok(fields)
}

/// What an existing results.csv holds: its rows, and whether its last line was cut off (a
/// run killed while writing; the cut line is dropped).
pub struct Existing {
    pub rows: Vec<Row>,
    pub partial_last_line: bool,
}

/// Reads a results.csv written by `mrta eval`; the error names the line.
pub fn read(text: &str) -> Result<Existing, String> {
    let old_header = format!("{}\n", COLUMNS[..OLD_COLUMNS].join(","));
    let Some(rest) = text
        .strip_prefix(header().as_str())
        .or_else(|| text.strip_prefix(old_header.as_str()))
    else {
        return Err(format!(
            "the first line is not the header {:?}",
            COLUMNS.join(",")
        ));
    };
    let mut rows = Vec::new();
    let mut partial_last_line = false;
    // Line numbers from 2: line 1 is the header.
    for (n, line) in (2..).zip(rest.split_inclusive('\n')) {
        let Some(body) = line.strip_suffix('\n') else {
            partial_last_line = true;
            break;
        };
        rows.push(Row::parse(body).map_err(|e| format!("line {n}: {e}"))?);
    }
    Ok(Existing {
        rows,
        partial_last_line,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn measured() -> Measured {
        Measured {
            completion_rate: 0.1 + 0.2,
            tasks_done: 3,
            tasks_total: 10,
            decisions: 17,
            decide_s_total: 1.25e-5,
            decide_s_median: f64::NAN,
            episode_s: 0.003,
            bound: None,
        }
    }

    #[test]
    fn rows_round_trip_bit_for_bit_with_quotes_and_errors() {
        let ok = Row {
            cell: "10x2".into(),
            scenario: "a,\"b\"".into(),
            method: "expert".into(),
            outcome: Ok(measured()),
        };
        let line = ok.line();
        assert!(line.ends_with(",,\n"), "{line}");
        let back = Row::parse(line.trim_end_matches('\n')).expect("parse");
        let (Ok(a), Ok(b)) = (&ok.outcome, &back.outcome) else {
            panic!("outcome")
        };
        assert_eq!(a.completion_rate.to_bits(), b.completion_rate.to_bits());
        assert!(b.decide_s_median.is_nan());
        assert_eq!(back.scenario, ok.scenario);
        let failed = Row {
            outcome: Err("robot-node 0 died, \"killed\"".into()),
            ..ok
        };
        let back = Row::parse(failed.line().trim_end_matches('\n')).expect("parse");
        assert_eq!(back, failed);
        // The offline optimum's bound; and a row of the 11-column files.
        let mut m = measured();
        m.decide_s_median = 0.5;
        m.bound = Some(7);
        let exact = Row {
            outcome: Ok(m),
            ..failed.clone()
        };
        let line = exact.line();
        assert!(line.ends_with(",,7\n"), "{line}");
        assert_eq!(
            Row::parse(line.trim_end_matches('\n')).expect("parse"),
            exact
        );
        let old = line.strip_suffix(",7\n").expect("bound last");
        let back = Row::parse(old).expect("old row");
        assert_eq!(back.outcome.expect("ok").bound, None);
        let old_file = format!("{}\n{old}\n", COLUMNS[..OLD_COLUMNS].join(","));
        assert_eq!(read(&old_file).expect("old file").rows.len(), 1);
    }

    #[test]
    fn a_cut_last_line_is_dropped_and_a_bad_line_is_named() {
        let row = Row {
            cell: "10x2".into(),
            scenario: "1".into(),
            method: "expert".into(),
            outcome: Ok(measured()),
        };
        let text = format!("{}{}{}", header(), row.line(), "10x2,2,exp");
        let e = read(&text).expect("read");
        assert_eq!(e.rows.len(), 1);
        assert!(e.partial_last_line);
        let bad = format!("{}{}10x2,2\n", header(), row.line());
        assert!(read(&bad).err().expect("bad").starts_with("line 3:"));
        assert!(read("cell,scenario\n").is_err());
    }
}
