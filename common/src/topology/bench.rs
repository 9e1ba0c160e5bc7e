//! Timing the operator (`mrta bench topology`, `cargo run --release -p mrta-common --example
//! topology`): generated capamtd scenarios, by task count, the whole operator and its two
//! stages. The clock is `measure`'s; nothing here is on a decision's path.

use super::{
    diagrams, distances, normalise, subclouds, TaskFacts, TdParams, TopoGraph, Wasserstein,
};
use crate::measure::{median, timed};
use crate::preset::Preset;

/// One task count's medians over its scenarios.
#[derive(Debug, Clone)]
pub struct TopologyRow {
    pub tasks: usize,
    pub scenarios: usize,
    /// The whole operator (`TopoGraph::compute`), milliseconds.
    pub total_ms: f64,
    /// Its stages: the diagrams of every sub-cloud, then W between every neighbour pair.
    pub persistence_ms: f64,
    pub wasserstein_ms: f64,
    /// Sub-cloud sizes (median, largest) and pairs per diagram (median), over all scenarios.
    pub cloud_median: usize,
    pub cloud_max: usize,
    pub pairs_median: usize,
    /// Neighbour pairs whose W is computed (i < j), per scenario (median).
    pub distances: usize,
    /// Per W, the pairs left after cancelling (both sides) and the matching's edges (medians).
    pub left: usize,
    pub edges: usize,
}

fn facts(tasks: usize, seed: u64) -> Vec<[f64; 4]> {
    normalise(&TaskFacts::of_tasks(
        &Preset::Capamtd.generate(tasks, 2, seed).tasks,
    ))
}

/// `scenarios` scenarios per task count (seeds 0..).
pub fn run(sizes: &[usize], scenarios: usize) -> Vec<TopologyRow> {
    let params = TdParams::default();
    sizes
        .iter()
        .map(|&n| {
            let (mut total, mut ph_t, mut w_t) = (Vec::new(), Vec::new(), Vec::new());
            let (mut clouds, mut pairs, mut dists) = (Vec::new(), Vec::new(), Vec::new());
            let (mut left, mut edges) = (Vec::new(), Vec::new());
            for seed in 0..scenarios as u64 {
                let points = facts(n, seed);
                let (_, t) = timed(|| TopoGraph::compute(&points, params));
                total.push(t * 1e3);
                // The stages, as `compute` runs them.
                let d = distances(&points);
                let subs = subclouds(&d, n, params);
                let (diagrams, t) = timed(|| diagrams(&d, n, &subs));
                ph_t.push(t * 1e3);
                let mut w = Wasserstein::default();
                let mut count = 0;
                let (_, t) = timed(|| {
                    let mut sum = 0.0;
                    for (i, s) in subs.iter().enumerate() {
                        for &j in s.iter().filter(|&&j| j as usize > i) {
                            sum += w.distance(&diagrams[i], &diagrams[j as usize]);
                            count += 1;
                            let (a, b, e) = w.last_problem();
                            left.push((a + b) as f64);
                            edges.push(e as f64);
                        }
                    }
                    sum
                });
                w_t.push(t * 1e3);
                dists.push(count as f64);
                clouds.extend(subs.iter().map(|s| s.len() as f64));
                pairs.extend(diagrams.iter().map(|p| p.len() as f64));
            }
            let cloud_max = clouds.iter().copied().fold(0.0, f64::max) as usize;
            TopologyRow {
                tasks: n,
                scenarios,
                total_ms: median(&mut total),
                persistence_ms: median(&mut ph_t),
                wasserstein_ms: median(&mut w_t),
                cloud_median: median(&mut clouds) as usize,
                cloud_max,
                pairs_median: median(&mut pairs) as usize,
                distances: median(&mut dists) as usize,
                left: median(&mut left) as usize,
                edges: median(&mut edges) as usize,
            }
        })
        .collect()
}

pub fn table(rows: &[TopologyRow]) -> String {
    let mut s = String::from(
        "| tasks | scenarios | operator (ms) | persistence (ms) | Wasserstein (ms) | sub-cloud median / max | pairs per diagram | W computed | pairs left per W | savings edges per W |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {:.2} | {:.2} | {:.2} | {} / {} | {} | {} | {} | {} |\n",
            r.tasks,
            r.scenarios,
            r.total_ms,
            r.persistence_ms,
            r.wasserstein_ms,
            r.cloud_median,
            r.cloud_max,
            r.pairs_median,
            r.distances,
            r.left,
            r.edges
        ));
    }
    s
}
