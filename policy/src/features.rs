//! The inputs of the contract's vocabulary, built from the deciding robot's knowledge: the
//! rows and columns of BiG-MRTA (SPEC 4.1, `Workspace::build_rows` and `open`), ordered nearest
//! first from the deciding robot (ties by id; robot row 0 is the deciding robot), cropped to a
//! fixed-size policy's T and R and padded with zero rows marked 0 in the masks (SPEC 4.2).
//!
//! The selection buffers are reused from one decision to the next; the only allocations per
//! decision are the input tensors tract consumes.

use std::sync::Arc;

use mrta_common::decision::{View, Workspace};
use mrta_common::env::Env;
use tract_onnx::prelude::*;

use crate::contract::{Contract, Input, Size, TaskGraph, ROBOT_FEATURES, TASK_FEATURES};
use crate::td::{TdGraph, TdShared};

/// Not kept by the crop.
pub const DROPPED: usize = usize::MAX;

/// Which rows and columns a decision feeds the model, and their features.
#[derive(Debug, Default)]
pub struct Features {
    /// Model task row -> column of `ws.open`, nearest first (`len` = real task rows).
    pub task_cols: Vec<usize>,
    /// Model robot row -> index in `ws.rows`; row 0 is the deciding robot.
    pub robot_rows: Vec<usize>,
    /// Column of `ws.open` -> model task row, or [`DROPPED`].
    pub col_slot: Vec<usize>,
    /// Index in `ws.rows` -> model robot row, or [`DROPPED`].
    pub row_slot: Vec<usize>,
    /// T and R as fed (the fixed sizes, or the real counts for dynamic sizes).
    pub t: usize,
    pub r: usize,
    task_feat: Vec<[f64; TASK_FEATURES]>,
    robot_feat: Vec<[f64; ROBOT_FEATURES]>,
    dist: Vec<f64>,
    /// The topological task graph of the released tasks (a `topological` contract only).
    td: Option<Arc<TdGraph>>,
    /// Where the graphs of this file's instances are kept.
    td_shared: Arc<TdShared>,
}

fn fed(size: Size, real: usize) -> usize {
    match size {
        Size::Fixed(n) => n,
        Size::Dynamic => real,
    }
}

impl Features {
    pub fn with_capacity(robots: usize, tasks: usize) -> Self {
        Features {
            task_cols: Vec::with_capacity(tasks),
            robot_rows: Vec::with_capacity(robots),
            col_slot: Vec::with_capacity(tasks),
            row_slot: Vec::with_capacity(robots),
            t: 0,
            r: 0,
            task_feat: Vec::with_capacity(tasks),
            robot_feat: Vec::with_capacity(robots),
            dist: Vec::with_capacity(tasks.max(robots)),
            td: None,
            td_shared: Arc::default(),
        }
    }

    /// Shares the topological graphs with the other instances of one loaded file.
    pub fn share_td(&mut self, shared: Arc<TdShared>) {
        self.td_shared = shared;
        self.td = None;
    }

    /// Makes the inputs that depend on the released tasks only (the topological task graph of
    /// a `topological` contract) ready, computing them only if they changed.
    pub fn prepare(&mut self, contract: &Contract, env: &Env, released: &[bool]) {
        if let TaskGraph::Topological(params) = contract.task_graph {
            let g = self.td_shared.get(self.td.as_ref(), env, released, params);
            self.td = Some(g);
        } else {
            self.td = None;
        }
    }

    /// The topological graph the last `select` used.
    pub fn td(&self) -> Option<&TdGraph> {
        self.td.as_deref()
    }

    /// Chooses and orders the rows and columns, and computes their features. `ws` has been
    /// prepared and its rows built, with the deciding robot's own row first.
    pub fn select(&mut self, contract: &Contract, view: &View<'_>, ws: &Workspace) {
        let env = view.env;
        let here = view.own.location();
        let t = view.t;
        self.prepare(contract, env, &view.know.released);
        // Tasks: the open columns, nearest first, ties by id (columns ascend by id).
        self.dist.clear();
        self.dist
            .extend(ws.open.iter().map(|&i| here.dist(env.task(i).pos)));
        self.task_cols.clear();
        self.task_cols.extend(0..ws.open.len());
        let dist = &self.dist;
        self.task_cols
            .sort_unstable_by(|&a, &b| dist[a].total_cmp(&dist[b]).then(a.cmp(&b)));
        self.t = fed(contract.tasks, ws.open.len());
        self.task_cols.truncate(self.t);
        self.col_slot.clear();
        self.col_slot.resize(ws.open.len(), DROPPED);
        for (slot, &c) in self.task_cols.iter().enumerate() {
            self.col_slot[c] = slot;
        }
        self.task_feat.clear();
        // u_i over the deciding robot's own capacity (SPEC 7.1, policy-contract.md#inputs).
        let capacity = f64::from(env.robot(view.me).capacity);
        for &c in &self.task_cols {
            let i = ws.open[c];
            let task = env.task(i);
            let u = ws.outstanding[i as usize - 1];
            self.task_feat.push([
                task.pos.x,
                task.pos.y,
                (task.deadline - t) / env.alpha,
                f64::from(u) / capacity,
            ]);
        }
        // Robots: the deciding robot's row first, then the peers nearest first (by projected
        // start point), ties by robot id.
        self.dist.clear();
        self.dist
            .extend(ws.rows.iter().map(|row| here.dist(row.start)));
        self.robot_rows.clear();
        let own = usize::from(ws.own_row && !ws.rows.is_empty());
        self.robot_rows.extend(own..ws.rows.len());
        let dist = &self.dist;
        let rows = &ws.rows;
        self.robot_rows.sort_unstable_by(|&a, &b| {
            dist[a]
                .total_cmp(&dist[b])
                .then(rows[a].robot.cmp(&rows[b].robot))
        });
        if own == 1 {
            self.robot_rows.insert(0, 0);
        }
        self.r = fed(contract.robots, ws.rows.len());
        self.robot_rows.truncate(self.r);
        self.row_slot.clear();
        self.row_slot.resize(ws.rows.len(), DROPPED);
        for (slot, &ri) in self.robot_rows.iter().enumerate() {
            self.row_slot[ri] = slot;
        }
        self.robot_feat.clear();
        for &ri in &self.robot_rows {
            let row = &ws.rows[ri];
            // Each row over its own robot's max range and capacity (SPEC 7.1).
            let own = env.robot(row.robot);
            self.robot_feat.push([
                row.start.x,
                row.start.y,
                row.range / own.max_range,
                f64::from(row.payload) / f64::from(own.capacity),
                (row.time - t) / env.alpha,
            ]);
        }
    }

    /// The SPEC 4 decision on model weights: `weights[a * t + b]` for model robot row a and
    /// task row b (only the feasible edges are read). Rows and columns the crop dropped get no
    /// edge: they leave `ws.rows` / `ws.open`; then the core's tie-break and matching decide.
    /// `row_map` and `col_map` are scratch buffers, reused between decisions.
    pub fn match_on(
        &self,
        view: &View<'_>,
        ws: &mut Workspace,
        weights: &[f64],
        row_map: &mut Vec<usize>,
        col_map: &mut Vec<usize>,
    ) -> Option<u32> {
        let t = self.t;
        row_map.clear();
        row_map.extend(self.row_slot.iter().copied().filter(|&s| s != DROPPED));
        col_map.clear();
        col_map.extend(self.col_slot.iter().copied().filter(|&s| s != DROPPED));
        let mut idx = 0;
        ws.rows.retain(|_| {
            idx += 1;
            self.row_slot[idx - 1] != DROPPED
        });
        let mut idx = 0;
        ws.open.retain(|_| {
            idx += 1;
            self.col_slot[idx - 1] != DROPPED
        });
        ws.build_graph(view.env, |_, r, c| weights[row_map[r] * t + col_map[c]]);
        ws.own_match()
    }

    /// The SPEC 4 decision of a residual policy: every edge of the whole bigraph (no row or
    /// column dropped) weighs the expert incentive times `exp(log_factor[a * t + b])` when its
    /// robot row a and task row b were fed, and the expert incentive alone otherwise; then the
    /// core's tie-break and one matching over the whole decide. A factor of exactly 0 leaves
    /// the expert's weight bit for bit, so a policy that outputs 0 everywhere decides as the
    /// expert does.
    pub fn match_residual(
        &self,
        view: &View<'_>,
        ws: &mut Workspace,
        log_factor: &[f64],
    ) -> Option<u32> {
        let t = self.t;
        let (rows, cols) = (&self.row_slot, &self.col_slot);
        // The rows outside the crop are the expert's: their kept edges by class (the
        // expert's fast path), the same graph as `build_graph` would give.
        ws.build_mixed_graph(
            view.env,
            |r| rows[r] == DROPPED,
            |om, r, c| {
                let (a, b) = (rows[r], cols[c]);
                if a == DROPPED || b == DROPPED {
                    return om;
                }
                let lf = log_factor[a * t + b];
                if lf == 0.0 {
                    om
                } else {
                    om * lf.exp()
                }
            },
        );
        ws.own_match()
    }

    /// The shape of one input of the vocabulary (batch 1) for this decision.
    pub fn dims(&self, input: Input) -> [usize; 3] {
        let (t, r) = (self.t, self.r);
        match input {
            Input::TaskFeatures => [1, t, TASK_FEATURES],
            Input::TaskGraph => [1, t, t],
            Input::TaskMask => [1, t, 1],
            Input::RobotFeatures => [1, r, ROBOT_FEATURES],
            Input::RobotGraph => [1, r, r],
            Input::RobotMask => [1, r, 1],
            Input::Depot => [1, 2, 1],
            Input::ActionMask => [1, t + 1, 1],
        }
    }

    /// The number of values of one input.
    pub fn len(&self, input: Input) -> usize {
        self.dims(input).iter().product()
    }

    /// Writes one input of the vocabulary into `out` (zeroed, `len(input)` values, row-major).
    pub fn fill(&self, input: Input, view: &View<'_>, ws: &Workspace, out: &mut [f32]) {
        let (t, r) = (self.t, self.r);
        match input {
            Input::TaskFeatures => rows_into(out, &self.task_feat),
            Input::RobotFeatures => rows_into(out, &self.robot_feat),
            Input::TaskGraph => match &self.td {
                Some(td) => {
                    let ids = self.task_cols.iter().map(|&c| ws.open[c]);
                    for (a, ia) in ids.clone().enumerate() {
                        for (b, ib) in ids.clone().enumerate() {
                            out[a * t + b] = td.weight(ia, ib) as f32;
                        }
                    }
                }
                None => graph_into(out, t, &self.task_feat),
            },
            Input::RobotGraph => graph_into(out, r, &self.robot_feat),
            Input::TaskMask => out[..self.task_cols.len()].fill(1.0),
            Input::RobotMask => out[..self.robot_rows.len()].fill(1.0),
            Input::Depot => {
                out[0] = view.env.depot.x as f32;
                out[1] = view.env.depot.y as f32;
            }
            Input::ActionMask => {
                out[0] = 1.0;
                for (slot, &c) in self.task_cols.iter().enumerate() {
                    if ws.feasible.binary_search(&ws.open[c]).is_ok() {
                        out[1 + slot] = 1.0;
                    }
                }
            }
        }
    }

    /// The tensor for one input of the vocabulary (batch 1).
    pub fn tensor(&self, input: Input, view: &View<'_>, ws: &Workspace) -> TractResult<Tensor> {
        let shape: TVec<usize> = match input {
            Input::TaskMask | Input::RobotMask | Input::Depot | Input::ActionMask => {
                self.dims(input)[..2].into()
            }
            _ => self.dims(input)[..].into(),
        };
        let mut tensor = Tensor::zero::<f32>(&shape)?;
        {
            let mut view_mut = tensor.try_as_plain_ram_mut()?;
            self.fill(input, view, ws, view_mut.as_slice_mut::<f32>()?);
        }
        Ok(tensor)
    }
}

fn rows_into<const W: usize>(out: &mut [f32], rows: &[[f64; W]]) {
    for (dst, src) in out.chunks_exact_mut(W).zip(rows) {
        for (d, s) in dst.iter_mut().zip(src) {
            *d = *s as f32;
        }
    }
}

/// `1 / (1 + |f_i - f_j|)` (L2 norm) over the real rows, zero diagonal, zero padding.
fn graph_into<const W: usize>(out: &mut [f32], n: usize, rows: &[[f64; W]]) {
    for (i, a) in rows.iter().enumerate() {
        for (j, b) in rows.iter().enumerate().skip(i + 1) {
            let d2: f64 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
            let v = (1.0 / (1.0 + d2.sqrt())) as f32;
            out[i * n + j] = v;
            out[j * n + i] = v;
        }
    }
}

#[cfg(test)]
mod tests {
    use mrta_common::env::Env;
    use mrta_common::knowledge::Knowledge;
    use mrta_common::scenario::{RobotOverride, Scenario};
    use mrta_common::world::RobotState;

    use super::*;
    use crate::contract::{Kind, TaskGraph};

    /// SPEC 7.1 and 7.2 in the inputs: u_i over the deciding robot's capacity, each robot row
    /// over its own robot's max range and capacity, and no row for a task not released yet.
    #[test]
    fn mixed_fleet_features_use_each_robots_own_values_and_only_released_tasks() {
        let mut s: Scenario = mrta_common::preset::Preset::Bigcam.generate(4, 2, 5);
        s.robots.overrides.push(RobotOverride {
            robot: 0,
            speed: None,
            max_range: Some(2.0),
            capacity: Some(3),
        });
        s.tasks[2].release = s.tasks[2].deadline / 2.0;
        s.validate().expect("valid");
        let env = Env::new(&s);
        let contract = Contract {
            kind: Kind::Incentive,
            tasks: Size::Dynamic,
            robots: Size::Dynamic,
            task_graph: TaskGraph::Feature,
            name: String::new(),
            description: String::new(),
            trained_on: String::new(),
            metadata: Vec::new(),
        };
        let know = Knowledge::initial(&env);
        for me in 0..2u32 {
            let own = RobotState::start(&env, me);
            let view = View {
                env: &env,
                me,
                t: 0.0,
                know: &know,
                own: &own,
            };
            let mut ws = Workspace::with_capacity(2, 4);
            ws.prepare(&view);
            assert!(ws.own_decision(&view), "robot {me} has a feasible task");
            let mut f = Features::with_capacity(2, 4);
            f.select(&contract, &view, &ws);
            let fed: Vec<u32> = f.task_cols.iter().map(|&c| ws.open[c]).collect();
            assert_eq!(fed.len(), 3, "task 3 is not released: {fed:?}");
            assert!(!fed.contains(&3));
            let capacity = [3.0, 6.0][me as usize];
            for (row, &i) in f.task_feat.iter().zip(&fed) {
                assert_eq!(row[3], f64::from(env.task(i).demand) / capacity);
            }
            // Both rows start full at the depot: 1 for range and payload, whatever the values.
            assert_eq!(f.robot_rows.len(), 2);
            for row in &f.robot_feat {
                assert_eq!((row[2], row[3]), (1.0, 1.0), "robot {me}: {row:?}");
            }
        }
    }

    /// A topological contract feeds CAPAM-TD's operator over the released tasks, cropped to
    /// the fed rows in their order, zero diagonal; the feature graph is not used.
    #[test]
    fn topological_task_graph_is_the_operator_on_the_fed_rows() {
        use mrta_common::topology::{normalise, TaskFacts, TdParams, TopoGraph};
        let mut s: Scenario = mrta_common::preset::Preset::Capamtd.generate(30, 3, 7);
        s.tasks[4].release = s.tasks[4].deadline / 2.0;
        s.validate().expect("valid");
        let env = Env::new(&s);
        let params = TdParams::default();
        let contract = Contract {
            kind: Kind::Direct,
            tasks: Size::Fixed(12),
            robots: Size::Dynamic,
            task_graph: TaskGraph::Topological(params),
            name: String::new(),
            description: String::new(),
            trained_on: String::new(),
            metadata: Vec::new(),
        };
        let know = Knowledge::initial(&env);
        let own = RobotState::start(&env, 0);
        let view = View {
            env: &env,
            me: 0,
            t: 0.0,
            know: &know,
            own: &own,
        };
        let mut ws = Workspace::with_capacity(3, 30);
        ws.prepare(&view);
        assert!(ws.own_decision(&view));
        let mut f = Features::with_capacity(3, 30);
        f.select(&contract, &view, &ws);
        // The operator over the 29 released tasks (task 5 is not), by hand.
        let released: Vec<u32> = (1..=30).filter(|&i| i != 5).collect();
        let facts: Vec<TaskFacts> = released
            .iter()
            .map(|&i| {
                let t = env.task(i);
                TaskFacts {
                    x: t.pos.x,
                    y: t.pos.y,
                    deadline: t.deadline,
                    demand: t.demand,
                }
            })
            .collect();
        let g = TopoGraph::compute(&normalise(&facts), params);
        let local = |id: u32| released.iter().position(|&i| i == id).expect("released");
        let mut out = vec![0.0f32; f.len(Input::TaskGraph)];
        f.fill(Input::TaskGraph, &view, &ws, &mut out);
        let ids: Vec<u32> = f.task_cols.iter().map(|&c| ws.open[c]).collect();
        assert_eq!(ids.len(), 12);
        let mut nonzero = 0;
        for (a, &ia) in ids.iter().enumerate() {
            for (b, &ib) in ids.iter().enumerate() {
                let want = g.weight(local(ia), local(ib)) as f32;
                assert_eq!(out[a * 12 + b], want, "({ia}, {ib})");
                nonzero += usize::from(want > 0.0);
            }
        }
        assert!(nonzero > 0, "some fed tasks are neighbours");
        // A second decision reuses the graph; a release makes a new one with the task in it.
        let first = f.td().map(|g| g as *const _);
        f.select(&contract, &view, &ws);
        assert_eq!(f.td().map(|g| g as *const _), first);
        let mut know = know.clone();
        know.released[4] = true;
        let view = View {
            know: &know,
            ..view
        };
        f.select(&contract, &view, &ws);
        assert_eq!(f.td().expect("graph").graph.len(), 30);
    }
}
