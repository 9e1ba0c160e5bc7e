//! The topological task graph as a policy input (docs/policy-contract.md, "The topological
//! task graph"): computed over the tasks released so far, once per episode and again at each
//! release, then cropped per decision like every other input.
//!
//! The operator is a pure function of the released tasks' facts, so instances may share one
//! computation: every instance of one loaded file holds the same [`TdShared`], which keeps the
//! last few graphs by their facts (the local engine's robots, and parallel episodes of
//! `mrta eval`, compute each once). A swarm's robot-nodes are separate processes and each
//! computes its own, as in the paper.

use std::sync::{Arc, Mutex};

use mrta_common::env::Env;
use mrta_common::topology::{normalise, TaskFacts, TdParams, TopoGraph};

/// Marks a task outside the graph (not released).
const OUTSIDE: u32 = u32::MAX;
/// Graphs a [`TdShared`] keeps.
const KEPT: usize = 8;

/// The operator over one set of released tasks.
#[derive(Debug)]
pub struct TdGraph {
    /// The facts it was computed from, ascending task id: its key.
    facts: Vec<(u32, TaskFacts)>,
    params: TdParams,
    /// `local[id - 1]`: the task's index in `graph`, or [`OUTSIDE`].
    local: Vec<u32>,
    pub graph: TopoGraph,
}

impl TdGraph {
    /// The released tasks' facts, ascending id.
    fn facts_of(env: &Env, released: &[bool]) -> Vec<(u32, TaskFacts)> {
        env.tasks
            .iter()
            .zip(released)
            .enumerate()
            .filter(|(_, (_, &r))| r)
            .map(|(idx, (t, _))| {
                (
                    idx as u32 + 1,
                    TaskFacts {
                        x: t.pos.x,
                        y: t.pos.y,
                        deadline: t.deadline,
                        demand: t.demand,
                    },
                )
            })
            .collect()
    }

    /// Whether this graph is the one for these released tasks.
    fn fits(&self, env: &Env, released: &[bool], params: TdParams) -> bool {
        if self.params != params || self.local.len() != env.tasks.len() {
            return false;
        }
        let mut k = 0;
        for (idx, (t, &r)) in env.tasks.iter().zip(released).enumerate() {
            if !r {
                continue;
            }
            let Some(&(id, f)) = self.facts.get(k) else {
                return false;
            };
            let same = id == idx as u32 + 1
                && f.x.to_bits() == t.pos.x.to_bits()
                && f.y.to_bits() == t.pos.y.to_bits()
                && f.deadline.to_bits() == t.deadline.to_bits()
                && f.demand == t.demand;
            if !same {
                return false;
            }
            k += 1;
        }
        k == self.facts.len()
    }

    /// Computes the operator over the released tasks.
    pub fn compute(env: &Env, released: &[bool], params: TdParams) -> Self {
        let facts = Self::facts_of(env, released);
        let points: Vec<TaskFacts> = facts.iter().map(|&(_, f)| f).collect();
        let graph = TopoGraph::compute(&normalise(&points), params);
        let mut local = vec![OUTSIDE; env.tasks.len()];
        for (k, &(id, _)) in facts.iter().enumerate() {
            local[id as usize - 1] = k as u32;
        }
        TdGraph {
            facts,
            params,
            local,
            graph,
        }
    }

    /// `task_graph` between tasks `a` and `b` (ids): 0 unless both are in the graph and
    /// neighbours.
    pub fn weight(&self, a: u32, b: u32) -> f64 {
        let (i, j) = (self.local[a as usize - 1], self.local[b as usize - 1]);
        if i == OUTSIDE || j == OUTSIDE {
            return 0.0;
        }
        self.graph.weight(i as usize, j as usize)
    }
}

/// The graphs computed by the instances of one loaded file.
#[derive(Debug, Default)]
pub struct TdShared(Mutex<Vec<Arc<TdGraph>>>);

impl TdShared {
    /// The graph for these released tasks: `current` if it fits, else a kept one, else a new
    /// computation (kept for the others).
    pub fn get(
        &self,
        current: Option<&Arc<TdGraph>>,
        env: &Env,
        released: &[bool],
        params: TdParams,
    ) -> Arc<TdGraph> {
        if let Some(g) = current.filter(|g| g.fits(env, released, params)) {
            return Arc::clone(g);
        }
        let mut kept = self.0.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(g) = kept.iter().find(|g| g.fits(env, released, params)) {
            return Arc::clone(g);
        }
        // Computed under the lock: the others would compute the same graph meanwhile.
        let g = Arc::new(TdGraph::compute(env, released, params));
        if kept.len() == KEPT {
            kept.remove(0);
        }
        kept.push(Arc::clone(&g));
        g
    }
}
