//! `mrta analyze topology`: CAPAM-TD's topological task graph of a scenario, as a file other
//! tools can check (docs/policy-contract.md, "The topological task graph").

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use mrta_common::files::{read_scenario, write_atomic};
use mrta_common::measure::timed;
use mrta_common::topology::{
    normalise, TaskFacts, TdParams, TopoGraph, DEFAULT_HOPS, DEFAULT_RADIUS,
};

#[derive(Debug, Args)]
pub struct TopologyArgs {
    /// The scenario: every task of it is in the graph, as at t = 0 with all released.
    #[arg(long)]
    pub scenario: PathBuf,
    /// Tasks closer than this (normalised points) are neighbours (`mrta.td.radius`).
    #[arg(long, default_value_t = DEFAULT_RADIUS)]
    pub radius: f64,
    /// A task's sub-cloud: the tasks within this many hops (`mrta.td.hops`).
    #[arg(long, default_value_t = DEFAULT_HOPS)]
    pub hops: u32,
    /// The JSON file to write: `{"format": "mrta-td/1", "radius", "hops", "diagrams",
    /// "task_graph"}` (diagrams per task as [birth, death] pairs; task_graph N x N).
    #[arg(long)]
    pub out: PathBuf,
}

/// Writes the file; returns the graph.
pub fn run(a: &TopologyArgs) -> anyhow::Result<TopoGraph> {
    let params =
        TdParams::new(a.radius, a.hops).map_err(|e| anyhow::anyhow!("--radius/--hops: {e}"))?;
    let scenario = read_scenario(&a.scenario)?;
    let facts = TaskFacts::of_tasks(&scenario.tasks);
    let (g, seconds) = timed(|| TopoGraph::compute(&normalise(&facts), params));
    write_atomic(&a.out, to_json(&g)).with_context(|| format!("writing {}", a.out.display()))?;
    let pairs: usize = g.diagrams.iter().map(Vec::len).sum();
    eprintln!(
        "{} tasks: {} diagram pairs, {} graph entries, computed in {:.1} ms; wrote {}",
        g.len(),
        pairs,
        g.entries(),
        seconds * 1e3,
        a.out.display()
    );
    Ok(g)
}

/// The `mrta-td/1` document.
#[derive(serde::Serialize)]
struct TdDocument<'a> {
    format: &'static str,
    radius: f64,
    hops: u32,
    diagrams: &'a [Vec<[f64; 2]>],
    task_graph: Vec<Vec<f64>>,
}

pub fn to_json(g: &TopoGraph) -> String {
    let n = g.len();
    let doc = TdDocument {
        format: "mrta-td/1",
        radius: g.params.radius,
        hops: g.params.hops,
        diagrams: &g.diagrams,
        task_graph: (0..n)
            .map(|i| (0..n).map(|j| g.weight(i, j)).collect())
            .collect(),
    };
    serde_json::to_string(&doc).expect("numbers and strings serialise") + "\n"
}
