//! CAPAM-TD's topological task graph (docs/policy-contract.md, "The topological task graph"):
//! each task's neighbourhood as a point cloud, its Vietoris-Rips persistence diagram (H0 and
//! H1 over Z/2), and `1 / (1 + W)` between neighbours, W the exact 1-Wasserstein distance of
//! their diagrams with a Euclidean ground metric.
//!
//! # Persistence
//!
//! Each sub-cloud's complex is the Rips filtration up to triangles and edge length
//! [`MAX_EDGE`]: vertices at 0, an edge at its length, a triangle at its longest edge. The
//! simplices are totally ordered by value, then dimension, then a combinatorial key (edges by
//! ascending colex index, triangles by descending one); the diagram does not depend on that
//! tie-break except for pairs of zero persistence, which are left out (as gudhi and ripser do;
//! they are never cheaper to match than the diagonal, so W does not see them either).
//!
//! - H0: the vertices all enter at 0 and a component dies at the edge that merges it, so the
//!   finite H0 pairs are `(0, l)` for the edges of the minimum spanning tree (in the total
//!   order) with `l <= MAX_EDGE` (Prim, `O(n^2)` on the dense distances).
//! - H1: persistent cohomology as in Ripser (Bauer 2021): the coboundary columns of the edges,
//!   from the last edge to the first, each reduced over Z/2 against the pivots found so far; a
//!   column's pivot (its earliest triangle) pairs the edge with that triangle. Clearing: the
//!   spanning-tree edges are paired in dimension 0, so their columns are skipped. Emergent
//!   pairs: a column whose earliest cofacet is not yet a pivot is already reduced; when that
//!   cofacet has the edge's own length it is found without enumerating the whole coboundary
//!   (with triangles in descending key order it is the one with the largest third vertex).
//!   Columns that reduce to zero are classes that never die within `MAX_EDGE`: left out.
//! - The enclosing radius (as in Ripser): with `e = min over c of max over v of |c - v|`, the
//!   complex at every value `t >= e` is a cone on `c` (each simplex joined to `c` is in it), so
//!   its homology is zero: every class is born and dies at or before `e`, and the simplices
//!   beyond `e` only make pairs of zero persistence, which are left out. The filtration is
//!   therefore cut at `min(MAX_EDGE, e)` with the same diagram (a neighbourhood of `k` hops
//!   of radius `r` has `e < k r`, 0.6 with the defaults, well inside `MAX_EDGE`).
//!
//! # Distance
//!
//! `W(A, B)` is the minimum over partial matchings of the Euclidean lengths of the matched
//! pairs plus `(death - birth) / sqrt 2` (the distance to the diagonal) for each unmatched
//! pair. Two exact reductions make it cheap between overlapping neighbourhoods:
//!
//! 1. Common pairs cancel: `W(A + C, B + C) = W(A, B)`. Take an optimal matching of the
//!    larger problem and join each point of C on the left to its twin on the right (cost 0):
//!    every point of A starts a path that ends at a point of B or at the diagonal, each B point
//!    likewise, and the rest are cycles or diagonal-to-diagonal paths through C. By the
//!    triangle inequality of `min(|x - y|, dx + dy)` (`dx` the distance to the diagonal, which
//!    is 1-Lipschitz), replacing each path by its ends costs no more, which gives a matching of
//!    A with B no dearer than the optimum of the larger problem; the other direction is matching
//!    C to itself.
//! 2. With `base = sum dx over A and B`, a partial matching M costs `base - sum over M of
//!    (da + db - |a - b|)`, so W is `base` minus a maximum weight matching on the pairs whose
//!    saving `da + db - |a - b|` is positive (others never help): common's exact
//!    [`Matcher`](crate::matching::Matcher) on a sparse bigraph instead of the
//!    `(|A| + |B|)^2` augmented assignment.

use std::collections::HashMap;

use crate::matching::{Bigraph, Matcher};
use crate::scenario::TaskSpec;

/// `mrta.td.radius` when the file does not say: the authors' code.
pub const DEFAULT_RADIUS: f64 = 0.3;
/// `mrta.td.hops` when the file does not say.
pub const DEFAULT_HOPS: u32 = 2;
/// The longest edge of the Rips complex of a sub-cloud.
pub const MAX_EDGE: f64 = 1.0;
/// The most hops a file may ask for (a neighbourhood is the whole component well before).
pub const MAX_HOPS: u32 = 64;

/// The operator's two parameters.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TdParams {
    /// Tasks closer than this (normalised points) are neighbours.
    pub radius: f64,
    /// A task's sub-cloud: the tasks within this many hops in the neighbour graph.
    pub hops: u32,
}

impl Default for TdParams {
    fn default() -> Self {
        TdParams {
            radius: DEFAULT_RADIUS,
            hops: DEFAULT_HOPS,
        }
    }
}

impl TdParams {
    /// Checks the values a file or a command line gave.
    pub fn new(radius: f64, hops: u32) -> Result<Self, String> {
        if !(radius.is_finite() && radius > 0.0) {
            return Err(format!("radius must be a finite number > 0, got {radius}"));
        }
        if hops == 0 || hops > MAX_HOPS {
            return Err(format!("hops must be 1 to {MAX_HOPS}, got {hops}"));
        }
        Ok(TdParams { radius, hops })
    }
}

/// A (birth, death) pair of a persistence diagram.
pub type Pair = [f64; 2];

/// What the operator reads of one task.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TaskFacts {
    pub x: f64,
    pub y: f64,
    pub deadline: f64,
    pub demand: u32,
}

impl TaskFacts {
    /// The facts of a scenario's tasks, in task order (every task, released online or not).
    pub fn of_tasks(tasks: &[TaskSpec]) -> Vec<TaskFacts> {
        tasks
            .iter()
            .map(|t| TaskFacts {
                x: t.x,
                y: t.y,
                deadline: t.deadline,
                demand: t.demand,
            })
            .collect()
    }
}

/// Step 1: `(x / X, y / Y, deadline / A, demand / W)` with X, Y, A, W the largest x, y,
/// deadline and demand over `tasks` (a largest value `<= 0` divides by 1 instead).
pub fn normalise(tasks: &[TaskFacts]) -> Vec<[f64; 4]> {
    let scale = |f: &dyn Fn(&TaskFacts) -> f64| {
        let m = tasks.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
        if m > 0.0 {
            m
        } else {
            1.0
        }
    };
    let s = [
        scale(&|t| t.x),
        scale(&|t| t.y),
        scale(&|t| t.deadline),
        scale(&|t| f64::from(t.demand)),
    ];
    tasks
        .iter()
        .map(|t| {
            [
                t.x / s[0],
                t.y / s[1],
                t.deadline / s[2],
                f64::from(t.demand) / s[3],
            ]
        })
        .collect()
}

/// Euclidean distance; `dist(p, q)` and `dist(q, p)` are the same bits.
pub fn dist(p: &[f64; 4], q: &[f64; 4]) -> f64 {
    let mut s = 0.0;
    for k in 0..4 {
        let d = p[k] - q[k];
        s += d * d;
    }
    s.sqrt()
}

/// All pairwise distances, `d[i * n + j]`.
pub fn distances(points: &[[f64; 4]]) -> Vec<f64> {
    let n = points.len();
    (0..n * n)
        .map(|k| dist(&points[k / n], &points[k % n]))
        .collect()
}

/// The operator over a set of tasks: their diagrams and the sparse symmetric task graph.
#[derive(Clone, Debug, PartialEq)]
pub struct TopoGraph {
    pub params: TdParams,
    /// Per task, its diagram: H0 and H1 pairs with a finite death and a positive persistence,
    /// as one set (equal pairs once), ascending by (birth, death).
    pub diagrams: Vec<Vec<Pair>>,
    /// Compressed rows: task i's neighbourhood `S_i \ {i}` ascending, with `1 / (1 + W)`.
    row_start: Vec<usize>,
    cols: Vec<u32>,
    vals: Vec<f64>,
}

impl TopoGraph {
    /// Computes the operator over these normalised points (step 1's output).
    pub fn compute(points: &[[f64; 4]], params: TdParams) -> Self {
        let n = points.len();
        let d = distances(points);
        let subclouds = subclouds(&d, n, params);
        let diagrams = diagrams(&d, n, &subclouds);
        let mut w = Wasserstein::default();
        let mut row_start = Vec::with_capacity(n + 1);
        let mut cols = Vec::new();
        let mut vals = Vec::new();
        for (i, s) in subclouds.iter().enumerate() {
            row_start.push(cols.len());
            for &j in s.iter().filter(|&&j| j as usize != i) {
                let j = j as usize;
                let v = if j < i {
                    // Row j is complete: the value is there (the relation is symmetric).
                    let row = &cols[row_start[j]..row_start[j + 1]];
                    let at = row
                        .binary_search(&(i as u32))
                        .expect("the k-hop relation is symmetric");
                    vals[row_start[j] + at]
                } else {
                    1.0 / (1.0 + w.distance(&diagrams[i], &diagrams[j]))
                };
                cols.push(j as u32);
                vals.push(v);
            }
        }
        row_start.push(cols.len());
        TopoGraph {
            params,
            diagrams,
            row_start,
            cols,
            vals,
        }
    }

    /// The number of tasks.
    pub fn len(&self) -> usize {
        self.diagrams.len()
    }

    pub fn is_empty(&self) -> bool {
        self.diagrams.is_empty()
    }

    /// `task_graph[i][j]`: `1 / (1 + W)` for j in i's neighbourhood, else 0 (and 0 for i = j).
    pub fn weight(&self, i: usize, j: usize) -> f64 {
        let (lo, hi) = (self.row_start[i], self.row_start[i + 1]);
        match self.cols[lo..hi].binary_search(&(j as u32)) {
            Ok(at) => self.vals[lo + at],
            Err(_) => 0.0,
        }
    }

    /// Task i's neighbours `j != i` with their weights, ascending j.
    pub fn row(&self, i: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
        let span = self.row_start[i]..self.row_start[i + 1];
        self.cols[span.clone()]
            .iter()
            .zip(&self.vals[span])
            .map(|(&j, &v)| (j as usize, v))
    }

    /// The number of stored (non-zero) entries.
    pub fn entries(&self) -> usize {
        self.cols.len()
    }

    /// The graph as bytes (a host's robots share one computation through a file:
    /// `mrta_policy::td`): `MRTA-TD1`, then little-endian radius (f64), hops, n (u32), per
    /// task its pair count (u32) and pairs (f64 birth, death), then the rows' entry counts
    /// (u32 each), the columns (u32) and the values (f64).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(
            32 + 16 * self.diagrams.iter().map(Vec::len).sum::<usize>() + 12 * self.cols.len(),
        );
        out.extend_from_slice(BYTES_MAGIC);
        out.extend_from_slice(&self.params.radius.to_le_bytes());
        let u32s = |out: &mut Vec<u8>, v: usize| out.extend_from_slice(&(v as u32).to_le_bytes());
        u32s(&mut out, self.params.hops as usize);
        u32s(&mut out, self.diagrams.len());
        for d in &self.diagrams {
            u32s(&mut out, d.len());
            for p in d {
                out.extend_from_slice(&p[0].to_le_bytes());
                out.extend_from_slice(&p[1].to_le_bytes());
            }
        }
        for w in self.row_start.windows(2) {
            u32s(&mut out, w[1] - w[0]);
        }
        for &c in &self.cols {
            out.extend_from_slice(&c.to_le_bytes());
        }
        for &v in &self.vals {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out
    }

    /// Reads [`TopoGraph::to_bytes`]'s output back; `None` if the bytes are not a whole,
    /// well-formed graph (rows ascending within 0..n without i itself, values in (0, 1]).
    pub fn from_bytes(bytes: &[u8]) -> Option<TopoGraph> {
        let mut r = Reader(bytes);
        if r.take(BYTES_MAGIC.len())? != BYTES_MAGIC {
            return None;
        }
        let radius = r.f64()?;
        let params = TdParams::new(radius, r.u32()?).ok()?;
        let n = r.u32()? as usize;
        // Every task takes at least 8 bytes (its pair count and row length): a bound on n
        // before anything is allocated from it.
        if n > r.0.len() / 8 {
            return None;
        }
        let mut diagrams = Vec::with_capacity(n);
        for _ in 0..n {
            let k = r.u32()? as usize;
            if k > r.0.len() / 16 {
                return None;
            }
            let mut d = Vec::with_capacity(k);
            for _ in 0..k {
                d.push([r.f64()?, r.f64()?]);
            }
            diagrams.push(d);
        }
        let mut row_start = Vec::with_capacity(n + 1);
        row_start.push(0usize);
        for _ in 0..n {
            let len = r.u32()? as usize;
            row_start.push(row_start.last()? + len);
        }
        let entries = *row_start.last()?;
        if entries > r.0.len() / 12 {
            return None;
        }
        let cols = (0..entries)
            .map(|_| r.u32())
            .collect::<Option<Vec<u32>>>()?;
        let vals = (0..entries)
            .map(|_| r.f64())
            .collect::<Option<Vec<f64>>>()?;
        if !r.0.is_empty() || vals.iter().any(|v| !(*v > 0.0 && *v <= 1.0)) {
            return None;
        }
        for (i, w) in row_start.windows(2).enumerate() {
            let row = &cols[w[0]..w[1]];
            if row.iter().any(|&c| c as usize >= n || c as usize == i)
                || row.windows(2).any(|p| p[0] >= p[1])
            {
                return None;
            }
        }
        Some(TopoGraph {
            params,
            diagrams,
            row_start,
            cols,
            vals,
        })
    }
}

/// The first bytes of [`TopoGraph::to_bytes`] (its format's version).
const BYTES_MAGIC: &[u8] = b"MRTA-TD1";

/// Little-endian reads off the front of a byte slice.
struct Reader<'a>(&'a [u8]);

impl<'a> Reader<'a> {
    fn take(&mut self, k: usize) -> Option<&'a [u8]> {
        if self.0.len() < k {
            return None;
        }
        let (head, rest) = self.0.split_at(k);
        self.0 = rest;
        Some(head)
    }

    fn u32(&mut self) -> Option<u32> {
        Some(u32::from_le_bytes(self.take(4)?.try_into().ok()?))
    }

    fn f64(&mut self) -> Option<f64> {
        Some(f64::from_le_bytes(self.take(8)?.try_into().ok()?))
    }
}

/// Steps 2 and 3: each point's sub-cloud (itself and the points within `hops` hops of the
/// radius graph), ascending.
pub fn subclouds(d: &[f64], n: usize, params: TdParams) -> Vec<Vec<u32>> {
    let adj: Vec<Vec<u32>> = (0..n)
        .map(|i| {
            (0..n)
                .filter(|&j| j != i && d[i * n + j] < params.radius)
                .map(|j| j as u32)
                .collect()
        })
        .collect();
    let mut seen = vec![usize::MAX; n];
    let mut front = Vec::new();
    let mut next = Vec::new();
    (0..n)
        .map(|i| {
            let mut s = vec![i as u32];
            seen[i] = i;
            front.clear();
            front.push(i as u32);
            for _ in 0..params.hops {
                next.clear();
                for &u in &front {
                    for &v in &adj[u as usize] {
                        if seen[v as usize] != i {
                            seen[v as usize] = i;
                            next.push(v);
                            s.push(v);
                        }
                    }
                }
                if next.is_empty() {
                    break;
                }
                std::mem::swap(&mut front, &mut next);
            }
            s.sort_unstable();
            s
        })
        .collect()
}

/// Step 4 for every sub-cloud: its diagram, from the distances `d` of all `n` points.
pub fn diagrams(d: &[f64], n: usize, subclouds: &[Vec<u32>]) -> Vec<Vec<Pair>> {
    let mut ph = Persistence::default();
    let mut dm = Vec::new();
    subclouds
        .iter()
        .map(|s| {
            dm.clear();
            for &a in s {
                let row = &d[a as usize * n..(a as usize + 1) * n];
                dm.extend(s.iter().map(|&b| row[b as usize]));
            }
            ph.diagram(&dm, s.len())
        })
        .collect()
}

/// The colex index of edge {a, b}, a < b.
fn edge_key(a: usize, b: usize) -> u64 {
    let (a, b) = (a as u64, b as u64);
    b * (b - 1) / 2 + a
}

/// The colex index of triangle {a, b, c}, a < b < c.
fn tri_key(a: usize, b: usize, c: usize) -> u64 {
    let (a, b, c) = (a as u64, b as u64, c as u64);
    c * (c - 1) * (c - 2) / 6 + b * (b - 1) / 2 + a
}

/// A triangle in filtration order: ascending value (`f64` bits of a value `>= 0` order as the
/// values), then descending colex key.
type Tri = (u64, u64);

fn tri(diam: f64, key: u64) -> Tri {
    (diam.to_bits(), u64::MAX - key)
}

fn tri_diam(t: Tri) -> f64 {
    f64::from_bits(t.0)
}

/// Reusable buffers of the persistence computation.
#[derive(Debug, Default)]
pub struct Persistence {
    in_tree: Vec<bool>,
    best: Vec<(f64, u64, usize)>,
    tree: Vec<bool>,
    columns: Vec<(f64, u64, u32, u32)>,
    pivot_of: HashMap<Tri, u32>,
    reduction: Vec<Vec<u32>>,
    heap: std::collections::BinaryHeap<std::cmp::Reverse<Tri>>,
    pairs: Vec<Pair>,
    /// The filtration's last value: `min(MAX_EDGE, enclosing radius)`.
    limit: f64,
}

impl Persistence {
    /// Step 4: the diagram of the cloud with these distances (`d[a * n + b]`, symmetric, zero
    /// diagonal): H0 and H1 pairs of positive persistence with a finite death, as one set,
    /// ascending.
    pub fn diagram(&mut self, d: &[f64], n: usize) -> Vec<Pair> {
        assert_eq!(d.len(), n * n, "a {n} x {n} distance matrix");
        self.pairs.clear();
        self.limit = (0..n)
            .map(|c| d[c * n..(c + 1) * n].iter().copied().fold(0.0, f64::max))
            .fold(MAX_EDGE, f64::min);
        self.h0(d, n);
        self.h1(d, n);
        let mut pairs = std::mem::take(&mut self.pairs);
        pairs.sort_unstable_by(|p, q| p[0].total_cmp(&q[0]).then(p[1].total_cmp(&q[1])));
        pairs.dedup_by(|p, q| p[0].to_bits() == q[0].to_bits() && p[1].to_bits() == q[1].to_bits());
        pairs
    }

    /// H0 by Prim in the total order (length, colex key); marks the tree's edges.
    fn h0(&mut self, d: &[f64], n: usize) {
        self.tree.clear();
        self.tree.resize(n * n, false);
        if n == 0 {
            return;
        }
        self.in_tree.clear();
        self.in_tree.resize(n, false);
        self.best.clear();
        self.best.resize(n, (f64::INFINITY, u64::MAX, usize::MAX));
        self.in_tree[0] = true;
        for (v, best) in self.best.iter_mut().enumerate().skip(1) {
            *best = (d[v], edge_key(0, v), 0);
        }
        for _ in 1..n {
            let mut pick = usize::MAX;
            for v in 0..n {
                if !self.in_tree[v]
                    && (pick == usize::MAX || {
                        let (a, b) = (self.best[v], self.best[pick]);
                        a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).is_lt()
                    })
                {
                    pick = v;
                }
            }
            let (len, _, from) = self.best[pick];
            self.in_tree[pick] = true;
            self.tree[pick * n + from] = true;
            self.tree[from * n + pick] = true;
            if len <= self.limit && len > 0.0 {
                self.pairs.push([0.0, len]);
            }
            for v in 0..n {
                if !self.in_tree[v] {
                    let cand = (d[pick * n + v], edge_key(pick.min(v), pick.max(v)), pick);
                    let b = self.best[v];
                    if cand.0.total_cmp(&b.0).then(cand.1.cmp(&b.1)).is_lt() {
                        self.best[v] = cand;
                    }
                }
            }
        }
    }

    /// The coboundary of edge {a, b} (a < b, length `len`) into the heap.
    fn push_coboundary(&mut self, d: &[f64], n: usize, a: usize, b: usize, len: f64) {
        for v in 0..n {
            if v == a || v == b {
                continue;
            }
            let diam = len.max(d[a * n + v]).max(d[b * n + v]);
            if diam <= self.limit {
                let key = if v < a {
                    tri_key(v, a, b)
                } else if v < b {
                    tri_key(a, v, b)
                } else {
                    tri_key(a, b, v)
                };
                self.heap.push(std::cmp::Reverse(tri(diam, key)));
            }
        }
    }

    /// The earliest cofacet of edge {a, b} without building its coboundary.
    fn first_cofacet(&self, d: &[f64], n: usize, a: usize, b: usize, len: f64) -> Option<Tri> {
        let key = |v: usize| {
            if v < a {
                tri_key(v, a, b)
            } else if v < b {
                tri_key(a, v, b)
            } else {
                tri_key(a, b, v)
            }
        };
        // A cofacet of the edge's own length comes first; among those, the largest key.
        for v in (0..n).rev() {
            if v != a && v != b && d[a * n + v] <= len && d[b * n + v] <= len {
                return Some(tri(len, key(v)));
            }
        }
        let mut first: Option<Tri> = None;
        for v in 0..n {
            if v == a || v == b {
                continue;
            }
            let diam = d[a * n + v].max(d[b * n + v]).max(len);
            if diam <= self.limit {
                let t = tri(diam, key(v));
                if first.is_none_or(|f| t < f) {
                    first = Some(t);
                }
            }
        }
        first
    }

    /// The pivot of the working column: its earliest triangle after Z/2 cancellation.
    fn pivot(&mut self) -> Option<Tri> {
        while let Some(std::cmp::Reverse(top)) = self.heap.pop() {
            if self.heap.peek() == Some(&std::cmp::Reverse(top)) {
                self.heap.pop();
            } else {
                self.heap.push(std::cmp::Reverse(top));
                return Some(top);
            }
        }
        None
    }

    /// H1 by reduction of the coboundary columns, last edge first.
    fn h1(&mut self, d: &[f64], n: usize) {
        self.columns.clear();
        for b in 1..n {
            for a in 0..b {
                let len = d[a * n + b];
                if len <= self.limit && !self.tree[a * n + b] {
                    self.columns.push((len, edge_key(a, b), a as u32, b as u32));
                }
            }
        }
        self.columns
            .sort_unstable_by(|x, y| y.0.total_cmp(&x.0).then(y.1.cmp(&x.1)));
        self.pivot_of.clear();
        self.reduction.clear();
        self.reduction.resize(self.columns.len(), Vec::new());
        let mut added: Vec<u32> = Vec::new();
        for ci in 0..self.columns.len() {
            let (len, _, a, b) = self.columns[ci];
            let (a, b) = (a as usize, b as usize);
            let Some(first) = self.first_cofacet(d, n, a, b, len) else {
                continue;
            };
            if let std::collections::hash_map::Entry::Vacant(e) = self.pivot_of.entry(first) {
                e.insert(ci as u32);
                if tri_diam(first) > len {
                    self.pairs.push([len, tri_diam(first)]);
                }
                continue;
            }
            self.heap.clear();
            self.push_coboundary(d, n, a, b, len);
            added.clear();
            while let Some(p) = self.pivot() {
                match self.pivot_of.get(&p).copied() {
                    None => {
                        self.pivot_of.insert(p, ci as u32);
                        if tri_diam(p) > len {
                            self.pairs.push([len, tri_diam(p)]);
                        }
                        // Keep the combination, each column once over Z/2.
                        added.sort_unstable();
                        let mut kept = Vec::with_capacity(added.len());
                        let mut k = 0;
                        while k < added.len() {
                            let mut m = k;
                            while m < added.len() && added[m] == added[k] {
                                m += 1;
                            }
                            if (m - k) % 2 == 1 {
                                kept.push(added[k]);
                            }
                            k = m;
                        }
                        self.reduction[ci] = kept;
                        break;
                    }
                    Some(cj) => {
                        let mut with = std::mem::take(&mut self.reduction[cj as usize]);
                        with.push(cj);
                        for &c in &with {
                            let (l, _, x, y) = self.columns[c as usize];
                            self.push_coboundary(d, n, x as usize, y as usize, l);
                        }
                        added.extend_from_slice(&with);
                        with.pop();
                        self.reduction[cj as usize] = with;
                    }
                }
            }
        }
    }
}

/// The saving of matching a with b instead of both with the diagonal (`da + db - |a - b|`).
fn saving(a: &Pair, b: &Pair) -> f64 {
    diag(a) + diag(b) - ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// The distance of a pair to the diagonal.
pub fn diag(p: &Pair) -> f64 {
    (p[1] - p[0]) / std::f64::consts::SQRT_2
}

/// Reusable buffers of the distance computation.
#[derive(Debug, Default)]
pub struct Wasserstein {
    only_a: Vec<Pair>,
    only_b: Vec<Pair>,
    graph: Bigraph,
    matcher: Matcher,
}

impl Wasserstein {
    /// Step 5: W(a, b) of two diagrams, each ascending by (birth, death) without repeats (as
    /// [`Persistence::diagram`] gives them).
    pub fn distance(&mut self, a: &[Pair], b: &[Pair]) -> f64 {
        // Cancel the common pairs (module documentation, reduction 1).
        self.only_a.clear();
        self.only_b.clear();
        let (mut i, mut j) = (0, 0);
        let order = |p: &Pair, q: &Pair| p[0].total_cmp(&q[0]).then(p[1].total_cmp(&q[1]));
        while i < a.len() || j < b.len() {
            match (a.get(i), b.get(j)) {
                (Some(p), Some(q)) => match order(p, q) {
                    std::cmp::Ordering::Less => {
                        self.only_a.push(*p);
                        i += 1;
                    }
                    std::cmp::Ordering::Greater => {
                        self.only_b.push(*q);
                        j += 1;
                    }
                    std::cmp::Ordering::Equal => {
                        i += 1;
                        j += 1;
                    }
                },
                (Some(p), None) => {
                    self.only_a.push(*p);
                    i += 1;
                }
                (None, Some(q)) => {
                    self.only_b.push(*q);
                    j += 1;
                }
                (None, None) => break,
            }
        }
        self.matched()
    }

    /// The last problem solved: pairs left on each side after cancelling, and the positive
    /// savings (edges of the matching).
    pub fn last_problem(&self) -> (usize, usize, usize) {
        (self.only_a.len(), self.only_b.len(), self.graph.num_edges())
    }

    /// W without cancelling common pairs: the plain reduction to a matching (tests).
    #[cfg(test)]
    pub(crate) fn distance_uncancelled(&mut self, a: &[Pair], b: &[Pair]) -> f64 {
        self.only_a.clear();
        self.only_a.extend_from_slice(a);
        self.only_b.clear();
        self.only_b.extend_from_slice(b);
        self.matched()
    }

    /// W of `only_a` and `only_b` (reduction 2).
    fn matched(&mut self) -> f64 {
        let base: f64 =
            self.only_a.iter().map(diag).sum::<f64>() + self.only_b.iter().map(diag).sum::<f64>();
        self.graph.reset(self.only_b.len());
        for p in &self.only_a {
            self.graph.push_row();
            for (c, q) in self.only_b.iter().enumerate() {
                let s = saving(p, q);
                if s > 0.0 {
                    self.graph.push_edge(c, s);
                }
            }
        }
        if self.graph.num_edges() == 0 {
            return base;
        }
        self.matcher.solve_from_zero(&self.graph);
        (base - self.matcher.total(&self.graph)).max(0.0)
    }
}

pub mod bench;
#[cfg(test)]
mod tests;
