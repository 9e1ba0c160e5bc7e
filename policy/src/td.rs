//! The topological task graph as a policy input (docs/policy-contract.md, "The topological
//! task graph"): computed over the tasks released so far, once per episode and again at each
//! release, then cropped per decision like every other input.
//!
//! The operator is a pure function of the released tasks' facts, so instances may share one
//! computation: every instance of one loaded file holds the same [`TdShared`], which keeps the
//! last few graphs by their facts (the local engine's robots, and parallel episodes of
//! `mrta eval`, compute each once). A swarm's robot-nodes are separate processes: each computes
//! its own, as in the paper, unless it is given a folder to share through
//! ([`TdShared::share_through`], robot-node `--td-cache`, which `mrta run --engine swarm` sets
//! to its run folder): then the robots of one host compute each graph once between them.
//!
//! # The shared folder
//!
//! A graph's file is named after the SHA-256 of what determines it (this program's version,
//! the parameters and the released tasks' facts, bit for bit) and holds the graph
//! ([`TopoGraph::to_bytes`]) followed by the SHA-256 of that name and the graph. A robot takes
//! the folder's lock for that name (an advisory lock on `NAME.lock`, which the system releases
//! when its holder dies), reads the file if it is there and whole, else computes the graph and
//! writes the file (atomically), and lets go. So the first robot computes and the others read
//! what it wrote; a file that is not whole, or not this graph, is computed again. A robot that
//! waits longer than [`LOCK_WAIT`] for the lock (a holder stopped, not dead), or meets an error
//! of the folder, computes its own and says so in its log: the folder only ever saves work.
//! The folder is as trusted as the policy file itself (it is the same user's disk).

use std::fs::{File, OpenOptions, TryLockError};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use sha2::{Digest, Sha256};

use mrta_common::env::Env;
use mrta_common::topology::{normalise, TaskFacts, TdParams, TopoGraph};

/// Marks a task outside the graph (not released).
const OUTSIDE: u32 = u32::MAX;
/// Graphs a [`TdShared`] keeps.
const KEPT: usize = 8;
/// The longest a robot waits for another to compute a shared graph before computing its own.
pub const LOCK_WAIT: Duration = Duration::from_secs(300);
/// The largest shared graph file read (a 500-task graph is about 1 MB).
const FILE_MAX: u64 = 1 << 30;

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
        let graph = Self::operator(&facts, params);
        Self::new(env, facts, params, graph)
    }

    fn operator(facts: &[(u32, TaskFacts)], params: TdParams) -> TopoGraph {
        let points: Vec<TaskFacts> = facts.iter().map(|&(_, f)| f).collect();
        TopoGraph::compute(&normalise(&points), params)
    }

    /// The operator over the released tasks, through the shared folder `dir` (module
    /// documentation): read if another process wrote it, else computed and written.
    pub fn through(dir: &Path, env: &Env, released: &[bool], params: TdParams) -> Self {
        let facts = Self::facts_of(env, released);
        let key = Self::key(&facts, params);
        let graph = match shared(dir, &key, facts.len(), params, || {
            Self::operator(&facts, params)
        }) {
            Ok(g) => g,
            Err(e) => {
                tracing::warn!(
                    "topological task graph: {e:#}; computing it without {}",
                    dir.display()
                );
                Self::operator(&facts, params)
            }
        };
        Self::new(env, facts, params, graph)
    }

    /// The name of the graph of these facts: SHA-256 hex of everything that determines it.
    fn key(facts: &[(u32, TaskFacts)], params: TdParams) -> String {
        let mut bytes = b"mrta-td-shared/1 ".to_vec();
        bytes.extend_from_slice(env!("CARGO_PKG_VERSION").as_bytes());
        bytes.extend_from_slice(&params.radius.to_bits().to_le_bytes());
        bytes.extend_from_slice(&params.hops.to_le_bytes());
        for (id, f) in facts {
            bytes.extend_from_slice(&id.to_le_bytes());
            for v in [f.x, f.y, f.deadline] {
                bytes.extend_from_slice(&v.to_bits().to_le_bytes());
            }
            bytes.extend_from_slice(&f.demand.to_le_bytes());
        }
        mrta_common::files::sha256_hex(&bytes)
    }

    fn new(env: &Env, facts: Vec<(u32, TaskFacts)>, params: TdParams, graph: TopoGraph) -> Self {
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

/// The graph named `key` in `dir`: read, or made by `compute` and written, under the lock.
fn shared(
    dir: &Path,
    key: &str,
    tasks: usize,
    params: TdParams,
    compute: impl FnOnce() -> TopoGraph,
) -> anyhow::Result<TopoGraph> {
    use anyhow::Context;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let lock_path = dir.join(format!("{key}.lock"));
    let lock = OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&lock_path)
        .with_context(|| format!("cannot open {}", lock_path.display()))?;
    take_lock(&lock, LOCK_WAIT).with_context(|| format!("lock {}", lock_path.display()))?;
    let path = dir.join(format!("{key}.td"));
    let seal = |graph: &[u8]| {
        let mut h = Sha256::new();
        h.update(key.as_bytes());
        h.update(graph);
        h.finalize()
    };
    if path.exists() {
        let bytes = mrta_common::files::read_bounded(&path, FILE_MAX, "shared task graph")?;
        let whole = bytes.len().checked_sub(32).and_then(|at| {
            let (graph, tag) = bytes.split_at(at);
            (seal(graph).as_slice() == tag).then_some(graph)
        });
        let graph = whole
            .and_then(TopoGraph::from_bytes)
            .filter(|g| g.len() == tasks && g.params == params);
        match graph {
            Some(g) => return Ok(g),
            None => tracing::warn!(
                "{} is not a whole graph of these tasks: computing it again",
                path.display()
            ),
        }
    }
    let graph = compute();
    let mut bytes = graph.to_bytes();
    let tag = seal(&bytes);
    bytes.extend_from_slice(&tag);
    mrta_common::files::write_atomic(&path, &bytes)?;
    // The lock goes with `lock` (closing the file releases it).
    Ok(graph)
}

/// Takes `file`'s exclusive lock, waiting at most `wait`.
fn take_lock(file: &File, wait: Duration) -> anyhow::Result<()> {
    let until = Instant::now() + wait;
    loop {
        match file.try_lock() {
            Ok(()) => return Ok(()),
            Err(TryLockError::WouldBlock) if Instant::now() < until => {
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(TryLockError::WouldBlock) => {
                anyhow::bail!("still held by another process after {wait:?}")
            }
            Err(TryLockError::Error(e)) => return Err(e.into()),
        }
    }
}

/// The graphs computed by the instances of one loaded file.
#[derive(Debug, Default)]
pub struct TdShared {
    kept: Mutex<Vec<Arc<TdGraph>>>,
    /// Where this host's processes share graphs, if they do.
    dir: OnceLock<PathBuf>,
}

impl TdShared {
    /// Shares the graphs with the other processes of this host through `dir` (module
    /// documentation). The first call counts.
    pub fn share_through(&self, dir: PathBuf) {
        let _ = self.dir.set(dir);
    }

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
        let mut kept = self.kept.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(g) = kept.iter().find(|g| g.fits(env, released, params)) {
            return Arc::clone(g);
        }
        // Computed under the lock: the others would compute the same graph meanwhile.
        let g = Arc::new(match self.dir.get() {
            Some(dir) => TdGraph::through(dir, env, released, params),
            None => TdGraph::compute(env, released, params),
        });
        if kept.len() == KEPT {
            kept.remove(0);
        }
        kept.push(Arc::clone(&g));
        g
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mrta_common::preset::Preset;

    fn env() -> Env {
        Env::new(&Preset::Capamtd.generate(60, 3, 5))
    }

    fn files(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .expect("folder")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn a_shared_folder_gives_the_computed_graph_and_recomputes_a_bad_file() {
        let tmp = tempfile::tempdir().expect("tmp");
        let dir = tmp.path().join("td");
        let env = env();
        let released = vec![true; env.tasks.len()];
        let params = TdParams::default();
        let alone = TdGraph::compute(&env, &released, params);

        // The first computes and writes; the folder then holds the graph and its lock.
        let first = TdGraph::through(&dir, &env, &released, params);
        assert_eq!(first.graph, alone.graph);
        let names = files(&dir);
        assert_eq!(names.len(), 2, "{names:?}");
        let file = dir.join(
            names
                .iter()
                .find(|n| n.ends_with(".td"))
                .expect("a .td file"),
        );
        let written = std::fs::read(&file).expect("written");

        // A second process reads it: proved by a file that differs in one value (sealed
        // again), which is what it gets.
        let graph_len = written.len() - 32;
        let mut other = written[..graph_len].to_vec();
        let last = graph_len - 8;
        other[last..].copy_from_slice(&0.5f64.to_le_bytes());
        let key = file
            .file_stem()
            .expect("stem")
            .to_string_lossy()
            .into_owned();
        let mut h = Sha256::new();
        h.update(key.as_bytes());
        h.update(&other);
        let tag = h.finalize();
        other.extend_from_slice(&tag);
        std::fs::write(&file, &other).expect("write");
        let read = TdGraph::through(&dir, &env, &released, params);
        assert_ne!(read.graph, alone.graph, "the file was not read");
        assert_eq!(read.graph.diagrams, alone.graph.diagrams);

        // A file cut short, or with a wrong seal, is computed again and rewritten.
        for bad in [written[..written.len() / 2].to_vec(), {
            let mut b = written.clone();
            b[10] ^= 1;
            b
        }] {
            std::fs::write(&file, &bad).expect("write");
            let again = TdGraph::through(&dir, &env, &released, params);
            assert_eq!(again.graph, alone.graph);
            assert_eq!(std::fs::read(&file).expect("rewritten"), written);
        }

        // Other released tasks are another graph, another file.
        let mut fewer = released.clone();
        fewer[0] = false;
        let g = TdGraph::through(&dir, &env, &fewer, params);
        assert_eq!(g.graph, TdGraph::compute(&env, &fewer, params).graph);
        assert_eq!(files(&dir).len(), 4);
    }

    #[test]
    fn a_held_lock_is_waited_for_within_the_bound_only() {
        let tmp = tempfile::tempdir().expect("tmp");
        let path = tmp.path().join("x.lock");
        let open = || {
            OpenOptions::new()
                .create(true)
                .truncate(false)
                .write(true)
                .open(&path)
                .expect("open")
        };
        let (a, b) = (open(), open());
        take_lock(&a, Duration::from_millis(10)).expect("free lock");
        let err = take_lock(&b, Duration::from_millis(50)).expect_err("held by a");
        assert!(err.to_string().contains("still held"), "{err}");
        drop(a);
        take_lock(&b, Duration::from_millis(50)).expect("released with its file");
    }

    #[test]
    fn an_unusable_folder_means_computing_alone() {
        let tmp = tempfile::tempdir().expect("tmp");
        // A file where the folder should be.
        let dir = tmp.path().join("td");
        std::fs::write(&dir, b"not a folder").expect("write");
        let env = env();
        let released = vec![true; env.tasks.len()];
        let g = TdGraph::through(&dir, &env, &released, TdParams::default());
        assert_eq!(
            g.graph,
            TdGraph::compute(&env, &released, TdParams::default()).graph
        );
    }
}
