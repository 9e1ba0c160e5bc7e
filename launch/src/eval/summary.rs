//! summary.json (`mrta-eval/1`): per cell, each method's completion statistics, its decision
//! times, and a paired t-test and Welch's test for every pair of methods. Built from the rows
//! of results.csv alone, so it always agrees with that file.

use std::collections::BTreeMap;

use serde::Serialize;

use super::rows::Row;
use super::stats::{self, Describe};

pub const FORMAT: &str = "mrta-eval/1";

#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct MethodSpec {
    pub label: String,
    pub policy: String,
    /// The policy files it loaded (none for a built-in rule).
    pub files: Vec<MethodFile>,
}

/// A policy file a method loaded, by content.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct MethodFile {
    pub path: String,
    pub sha256: String,
}

/// How the evaluation was set up.
#[derive(Clone, Debug, Serialize)]
pub struct Meta {
    /// `grid bigcam`, `cells 10x2,12x3` or `scenarios DIR`.
    pub source: String,
    pub preset: Option<String>,
    pub engine: String,
    /// Scenarios per cell (the largest cell's, for --scenarios).
    pub samples: usize,
    pub seed: u64,
    /// Seed of sample 0; sample i has first_seed + i.
    pub first_seed: u64,
    /// The methods in the order given; `label` is the `method` column.
    pub methods: Vec<MethodSpec>,
}

/// One method's decision times in one cell (means over its finished episodes): the Table I
/// analogue.
#[derive(Clone, Debug, Serialize)]
pub struct Timing {
    pub decisions_mean: Option<f64>,
    /// Compute spent in decisions per episode, seconds.
    pub decide_s_total_mean: Option<f64>,
    /// Compute per decision: the sum of decide_s_total over the sum of decisions, seconds.
    pub decide_s_per_decision: Option<f64>,
    /// Median over episodes of each episode's median decision time, seconds.
    pub decide_s_median_median: Option<f64>,
    pub episode_s_mean: Option<f64>,
}

/// Method `a` against method `b` in one cell. `n`, `mean_diff` (mean of a - b), `t` and `p`
/// are the paired test on the scenarios both finished; `welch_t` and `welch_p` use every
/// finished episode of each. Completion as a fraction.
#[derive(Clone, Debug, Serialize)]
pub struct PairTest {
    pub a: String,
    pub b: String,
    pub n: usize,
    pub mean_diff: Option<f64>,
    pub t: Option<f64>,
    pub p: Option<f64>,
    pub welch_t: Option<f64>,
    pub welch_p: Option<f64>,
}

/// One method against the offline optimum (method `exact`) in one cell, over the scenarios
/// both finished. Gaps are fractions: `gap` is 1 - done / exact's done (a lower estimate of
/// the gap to the optimum when exact stopped at its time limit), `gap_to_bound` is
/// 1 - done / exact's bound (an upper estimate); scenarios where the divisor is 0 are left
/// out of that mean. `points` is exact's completion minus this method's.
#[derive(Clone, Debug, Serialize)]
pub struct Gap {
    pub n: usize,
    pub gap: Option<f64>,
    pub gap_to_bound: Option<f64>,
    pub points: Option<f64>,
}

/// The offline optimum in one cell and every other method's gap to it.
#[derive(Clone, Debug, Serialize)]
pub struct Optimality {
    /// The label of the `exact` method.
    pub exact: String,
    pub n: usize,
    /// Scenarios where exact proved its plan optimal (tasks done = bound).
    pub proven: usize,
    pub tasks_done_mean: Option<f64>,
    pub bound_mean: Option<f64>,
    pub gaps: BTreeMap<String, Gap>,
}

#[derive(Clone, Debug, Serialize)]
pub struct CellSummary {
    pub cell: String,
    /// Completion rate (fraction) per method label.
    pub methods: BTreeMap<String, Describe>,
    pub tests: Vec<PairTest>,
    pub timing: BTreeMap<String, Timing>,
    /// Failed episodes per method label (absent: none).
    pub failed: BTreeMap<String, usize>,
    /// Present when method `exact` ran in this cell.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub optimality: Option<Optimality>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub format: &'static str,
    #[serde(flatten)]
    pub meta: Meta,
    pub episodes: usize,
    pub failed: usize,
    pub cells: Vec<CellSummary>,
}

/// The finished episodes of one method in one cell: scenario id -> row values.
fn finished<'a>(
    rows: &'a [Row],
    cell: &str,
    method: &str,
) -> BTreeMap<&'a str, &'a super::episode::Measured> {
    rows.iter()
        .filter(|r| r.cell == cell && r.method == method)
        .filter_map(|r| r.outcome.as_ref().ok().map(|m| (r.scenario.as_str(), m)))
        .collect()
}

fn timing(done: &BTreeMap<&str, &super::episode::Measured>) -> Timing {
    let col = |f: fn(&super::episode::Measured) -> f64| -> Vec<f64> {
        done.values().map(|m| f(m)).collect()
    };
    let decisions: f64 = done.values().map(|m| m.decisions as f64).sum();
    let total: f64 = done.values().map(|m| m.decide_s_total).sum();
    let mut medians: Vec<f64> = col(|m| m.decide_s_median)
        .into_iter()
        .filter(|x| !x.is_nan())
        .collect();
    medians.sort_by(f64::total_cmp);
    Timing {
        decisions_mean: stats::mean(&col(|m| m.decisions as f64)),
        decide_s_total_mean: stats::mean(&col(|m| m.decide_s_total)),
        decide_s_per_decision: (decisions > 0.0).then(|| total / decisions),
        decide_s_median_median: stats::quantile(&medians, 0.5),
        episode_s_mean: stats::mean(&col(|m| m.episode_s)),
    }
}

/// The mean of `f(exact, other)` over the scenarios both finished where it is defined.
fn paired_mean(
    exact: &BTreeMap<&str, &super::episode::Measured>,
    other: &BTreeMap<&str, &super::episode::Measured>,
    f: impl Fn(&super::episode::Measured, &super::episode::Measured) -> Option<f64>,
) -> Option<f64> {
    let v: Vec<f64> = exact
        .iter()
        .filter_map(|(s, e)| other.get(s).and_then(|o| f(e, o)))
        .collect();
    stats::mean(&v)
}

fn optimality(
    labels: &[String],
    exact: usize,
    done: &[BTreeMap<&str, &super::episode::Measured>],
) -> Option<Optimality> {
    let e = &done[exact];
    if e.is_empty() {
        return None;
    }
    let bound = |m: &super::episode::Measured| m.bound.unwrap_or(m.tasks_done);
    let mut gaps = BTreeMap::new();
    for (i, l) in labels.iter().enumerate() {
        if i == exact {
            continue;
        }
        let o = &done[i];
        gaps.insert(
            l.clone(),
            Gap {
                n: e.keys().filter(|s| o.contains_key(*s)).count(),
                gap: paired_mean(e, o, |e, o| {
                    (e.tasks_done > 0).then(|| 1.0 - o.tasks_done as f64 / e.tasks_done as f64)
                }),
                gap_to_bound: paired_mean(e, o, |e, o| {
                    (bound(e) > 0).then(|| 1.0 - o.tasks_done as f64 / bound(e) as f64)
                }),
                points: paired_mean(e, o, |e, o| Some(e.completion_rate - o.completion_rate)),
            },
        );
    }
    Some(Optimality {
        exact: labels[exact].clone(),
        n: e.len(),
        proven: e.values().filter(|m| bound(m) == m.tasks_done).count(),
        tasks_done_mean: stats::mean(&e.values().map(|m| m.tasks_done as f64).collect::<Vec<_>>()),
        bound_mean: stats::mean(&e.values().map(|m| bound(m) as f64).collect::<Vec<_>>()),
        gaps,
    })
}

pub fn build(meta: Meta, cells: &[String], rows: &[Row]) -> Summary {
    let exact = meta
        .methods
        .iter()
        .position(|m| m.policy == super::episode::EXACT);
    let labels: Vec<String> = meta.methods.iter().map(|m| m.label.clone()).collect();
    let mut out = Vec::new();
    for cell in cells {
        let done: Vec<BTreeMap<&str, &super::episode::Measured>> =
            labels.iter().map(|l| finished(rows, cell, l)).collect();
        let values =
            |i: usize| -> Vec<f64> { done[i].values().map(|m| m.completion_rate).collect() };
        let mut tests = Vec::new();
        for a in 0..labels.len() {
            for b in a + 1..labels.len() {
                let (xa, xb): (Vec<f64>, Vec<f64>) = done[a]
                    .iter()
                    .filter_map(|(s, ma)| {
                        done[b]
                            .get(s)
                            .map(|mb| (ma.completion_rate, mb.completion_rate))
                    })
                    .unzip();
                let diffs: Vec<f64> = xa.iter().zip(&xb).map(|(x, y)| x - y).collect();
                let paired = stats::paired(&xa, &xb);
                let welch = stats::welch(&values(a), &values(b));
                tests.push(PairTest {
                    a: labels[a].clone(),
                    b: labels[b].clone(),
                    n: xa.len(),
                    mean_diff: stats::mean(&diffs),
                    t: paired.t,
                    p: paired.p,
                    welch_t: welch.t,
                    welch_p: welch.p,
                });
            }
        }
        let mut failed = BTreeMap::new();
        for l in &labels {
            let n = rows
                .iter()
                .filter(|r| r.cell == *cell && r.method == *l && r.outcome.is_err())
                .count();
            if n > 0 {
                failed.insert(l.clone(), n);
            }
        }
        out.push(CellSummary {
            cell: cell.clone(),
            methods: labels
                .iter()
                .enumerate()
                .map(|(i, l)| (l.clone(), Describe::of(&values(i))))
                .collect(),
            tests,
            timing: labels
                .iter()
                .enumerate()
                .map(|(i, l)| (l.clone(), timing(&done[i])))
                .collect(),
            failed,
            optimality: exact.and_then(|x| optimality(&labels, x, &done)),
        });
    }
    Summary {
        format: FORMAT,
        meta,
        episodes: rows.len(),
        failed: rows.iter().filter(|r| r.outcome.is_err()).count(),
        cells: out,
    }
}
