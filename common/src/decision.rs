//! The decision rules of SPEC 4: open and feasible tasks, the bigraph rows of BiG-MRTA, the
//! expert incentive with its tie-break, the matching, and the rule that turns a policy's choice
//! into an action. Every engine and every policy path calls these; none has a copy.

use crate::env::{Env, Target};
use crate::geom::Point;
use crate::knowledge::Knowledge;
use crate::matching::{Bigraph, Matcher};
use crate::rng::{StableRng, Stream};
use crate::world::{Action, RobotState};

/// A row of the bigraph: a robot projected to where and when it can next start a task.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Row {
    pub robot: u32,
    /// q: the start point.
    pub start: Point,
    /// s: the start time.
    pub time: f64,
    pub range: f64,
    pub payload: u32,
}

/// Everything a policy may look at when robot `me` decides at time `t`.
#[derive(Clone, Copy, Debug)]
pub struct View<'a> {
    pub env: &'a Env,
    pub me: u32,
    pub t: f64,
    pub know: &'a Knowledge,
    pub own: &'a RobotState,
}

/// Buffers reused from one decision to the next, so that deciding allocates nothing once warm.
#[derive(Debug, Default)]
pub struct Workspace {
    /// u_i per task (`[i - 1]`).
    pub outstanding: Vec<u32>,
    /// Open task ids, ascending: the bigraph's columns.
    pub open: Vec<u32>,
    /// The deciding robot's feasible task ids, ascending.
    pub feasible: Vec<u32>,
    /// Bigraph rows; `rows[0]` is the deciding robot when `own_row` is true.
    pub rows: Vec<Row>,
    pub own_row: bool,
    pub graph: Bigraph,
    pub matcher: Matcher,
    /// One row's candidate edges (weight, column) while the graph is built.
    candidates: Vec<(f64, usize)>,
    /// Expert weights per distinct row start (NaN: no edge), `open.len()` per class; rows that
    /// start at the same place and time with the same range and speed share them (at t = 0,
    /// all rows of a homogeneous team).
    omega: Vec<f64>,
    /// (start, time, range, speed) of each class in `omega`.
    classes: Vec<(Point, f64, f64, f64)>,
    /// Per class: its number of edges; whether `omega` holds every edge's weight (a class
    /// with a row that is not the expert's, or a small graph); its first row.
    class_edges: Vec<usize>,
    class_full: Vec<bool>,
    first_row: Vec<usize>,
    /// The open tasks' facts in columns, for the approximate ranking of `assign_classes`.
    open_facts: OpenFacts,
    /// Each row's class; `build_expert_graph`: per class the columns sure to be kept and the
    /// columns of its band (`picks[picks_at[c]..]`: sure ones, then band ones), how many of
    /// each, and the class's edge count.
    class_of: Vec<usize>,
    picks: Vec<u32>,
    picks_at: Vec<(usize, usize, usize, usize)>,
    /// Scratch: one class's weights being ranked.
    ranked: Vec<f64>,
}

/// The band of `Workspace::build_expert_graph`: a tie-break factor is in [1, 1 + 1e-9), so
/// only expert weights within this factor of the threshold can trade places with it.
const TIE_BAND: f64 = 1.0 + 2e-9;

/// x, y, deadline and d(x, depot) of each open task, one vector each (column order).
#[derive(Debug, Default)]
struct OpenFacts {
    x: Vec<f64>,
    y: Vec<f64>,
    deadline: Vec<f64>,
    to_depot: Vec<f64>,
}

impl OpenFacts {
    fn reserve(&mut self, tasks: usize) {
        for v in [
            &mut self.x,
            &mut self.y,
            &mut self.deadline,
            &mut self.to_depot,
        ] {
            v.reserve(tasks);
        }
    }

    fn fill(&mut self, env: &Env, open: &[u32]) {
        for v in [
            &mut self.x,
            &mut self.y,
            &mut self.deadline,
            &mut self.to_depot,
        ] {
            v.clear();
        }
        for &i in open {
            let t = env.task(i);
            self.x.push(t.pos.x);
            self.y.push(t.pos.y);
            self.deadline.push(t.deadline);
            self.to_depot.push(t.to_depot);
        }
    }
}

/// `assign_classes` ranks on [`exp_poly`] from this many open tasks (and more than twice as
/// many as rows).
const APPROX_FROM_COLS: usize = 64;

/// A bound on the relative error of [`exp_poly`] on [-1, 0] (its remainder: below 4.3e-6).
const APPROX_EXP_ERROR: f64 = 2e-5;

/// exp(x) to within [`APPROX_EXP_ERROR`] (relative) for x in [-1, 0], where the expert's
/// exponent -f / alpha lies (0 <= f <= deadline <= alpha): e^-1/2 e^y, y = x + 1/2, by
/// Taylor to y^6 (remainder below 0.5^7 / 7! e^1/2 / e^-1/2 < 4.3e-6). Branch-free, so that
/// a loop over a class's columns vectorises. For ranking edges only: a weight that reaches the bigraph is always
/// `expert_edge`'s.
#[inline]
fn exp_poly(x: f64) -> f64 {
    let y = x + 0.5;
    let p = 1.0 / 720.0;
    let p = p * y + 1.0 / 120.0;
    let p = p * y + 1.0 / 24.0;
    let p = p * y + 1.0 / 6.0;
    let p = p * y + 0.5;
    let p = p * y + 1.0;
    let p = p * y + 1.0;
    0.606_530_659_712_633_4 * p
}

/// A policy: given the view and the prepared workspace (outstanding, open, feasible filled in),
/// proposes a task for the deciding robot, or none. The engine enforces feasibility.
pub trait Policy: Send {
    fn name(&self) -> &str;
    /// Once, when the robot is made (before the episode's first event): work that depends on
    /// the episode only (a learned policy's topological task graph), so that it is not paid
    /// inside a decision. What it computes must not change any decision.
    fn prepare(&mut self, _env: &Env, _know: &Knowledge) {}
    fn choose(&mut self, view: &View<'_>, ws: &mut Workspace) -> Option<u32>;
    /// Decisions so far that fell back to the expert rule (a learned policy whose output was
    /// unusable for that decision).
    fn fallbacks(&self) -> u64 {
        0
    }
}

/// Tie-break factor of SPEC 4.1: `1 + 1e-9 * h(k, i)`.
#[inline]
pub fn tie_break(k: u32, i: u32) -> f64 {
    let h = (u64::from(k) * 2_654_435_761 + u64::from(i) * 40_503) % 65_536;
    1.0 + 1e-9 * (h as f64 / 65_536.0)
}

/// Whether the edge (row, task i) exists; if so its expert weight omega = l * exp(-f / alpha),
/// before the tie-break. f = s + d(q, x_i) / v_k (the row's robot's speed, SPEC 7.1),
/// l = range - d(q, x_i) - d(x_i, depot).
#[inline]
pub fn expert_edge(env: &Env, row: &Row, i: u32) -> Option<f64> {
    let task = env.task(i);
    let d = row.start.dist(task.pos);
    let f = env.arrival(row.robot, row.time, d);
    if f > task.deadline {
        return None;
    }
    let l = row.range - d - task.to_depot;
    if l >= 0.0 {
        Some(l * (-f / env.alpha).exp())
    } else {
        None
    }
}

/// SPEC 3: task i is feasible for the deciding robot r, at its own speed (SPEC 7.1; the task
/// must be open).
#[inline]
pub fn feasible(env: &Env, r: u32, own: &RobotState, t: f64, i: u32) -> bool {
    let task = env.task(i);
    let d = own.location().dist(task.pos);
    own.payload > 0 && env.arrival(r, t, d) <= task.deadline && d + task.to_depot <= own.range
}

/// Whether robot r is home: at the depot, its own full range and payload (SPEC 7.1).
pub fn is_home(env: &Env, r: u32, own: &RobotState) -> bool {
    let values = env.robot(r);
    own.location() == env.depot && own.range == values.max_range && own.payload == values.capacity
}

impl Workspace {
    pub fn new() -> Self {
        Self::default()
    }

    /// A workspace sized for `robots` x `tasks`, so that no decision allocates.
    pub fn with_capacity(robots: usize, tasks: usize) -> Self {
        let mut ws = Self::default();
        ws.outstanding.reserve(tasks);
        ws.open.reserve(tasks);
        ws.feasible.reserve(tasks);
        ws.rows.reserve(robots);
        ws.candidates.reserve(tasks);
        ws.omega.reserve(robots * tasks);
        ws.classes.reserve(robots);
        ws.class_edges.reserve(robots);
        ws.class_full.reserve(robots);
        ws.first_row.reserve(robots);
        ws.open_facts.reserve(tasks);
        ws.class_of.reserve(robots);
        ws.picks.reserve(robots * tasks);
        ws.picks_at.reserve(robots);
        ws.ranked.reserve(tasks);
        // Each row keeps at most `robots` edges (see `build_graph`).
        ws.graph.reserve(robots, robots * robots.min(tasks));
        ws.matcher.reserve(robots, tasks);
        ws
    }

    /// Fills outstanding, open and feasible for this view.
    pub fn prepare(&mut self, view: &View<'_>) {
        let env = view.env;
        view.know.outstanding(&mut self.outstanding);
        self.open.clear();
        self.feasible.clear();
        let known = &view.know.released;
        for (idx, ((&u, task), &released)) in self
            .outstanding
            .iter()
            .zip(&env.tasks)
            .zip(known)
            .enumerate()
        {
            // A task not released yet exists for no robot (SPEC 7.2).
            if released && u > 0 && task.deadline >= view.t {
                let id = idx as u32 + 1;
                self.open.push(id);
                if feasible(env, view.me, view.own, view.t, id) {
                    self.feasible.push(id);
                }
            }
        }
    }

    /// The bigraph rows of SPEC 4.1: the deciding robot first, then every peer with a record
    /// that has not retired (ascending id), projected to the end of its leg with its own speed,
    /// max range and capacity (SPEC 7.1); rows with payload 0 or range <= 0 dropped.
    pub fn build_rows(&mut self, view: &View<'_>) {
        let env = view.env;
        let t = view.t;
        self.rows.clear();
        let own = Row {
            robot: view.me,
            start: view.own.location(),
            time: t,
            range: view.own.range,
            payload: view.own.payload,
        };
        self.own_row = own.payload > 0 && own.range > 0.0;
        if self.own_row {
            self.rows.push(own);
        }
        for (k, rec) in view.know.robots.iter().enumerate() {
            let k = k as u32;
            if k == view.me || rec.retired {
                continue;
            }
            let mut row = Row {
                robot: k,
                start: rec.dest,
                time: rec.arrival.max(t),
                range: rec.range_after,
                payload: rec.payload,
            };
            let values = env.robot(k);
            match rec.target {
                Some(Target::Task(j)) => {
                    let w = view.know.tasks[j as usize - 1].remaining;
                    row.payload = rec.payload.saturating_sub(w);
                }
                Some(Target::Depot) => {
                    row.payload = values.capacity;
                    row.range = values.max_range;
                }
                None => {}
            }
            if row.payload == 0 {
                row.time = env.arrival(k, row.time, rec.dest.dist(env.depot));
                row.start = env.depot;
                row.range = values.max_range;
                row.payload = values.capacity;
            }
            if row.payload > 0 && row.range > 0.0 {
                self.rows.push(row);
            }
        }
    }

    /// Fills the bigraph over `rows` x `open` with the edges that exist (SPEC 4.1), weighted by
    /// `weight` (given the edge's expert weight, the row index and the column index) times the
    /// tie-break.
    ///
    /// Each row keeps only its `rows.len()` heaviest edges (ties by column). That changes no
    /// optimum: in a maximum weight matching a row matched outside its K heaviest edges, with
    /// K = the number of rows, can move to one of those K columns that no other row holds
    /// (the other K - 1 rows hold at most K - 1) without losing weight, so some maximum weight
    /// matching of the full graph lies in the kept one, and the kept graph has no better one.
    pub fn build_graph(&mut self, env: &Env, weight: impl FnMut(f64, usize, usize) -> f64) {
        self.build_mixed_graph(env, |_| false, weight);
    }

    /// Each row's class (rows that start at the same place and time with the same range and
    /// speed share one), each class's edge count in `class_edges`, and its expert weights in
    /// `omega` (NaN: no edge), in the order the rows first meet them.
    ///
    /// A class whose rows are all `expert` rows with more than `keep` edges keeps only edges
    /// near its `keep` heaviest (see `build_mixed_graph`): its `omega` holds the exact weight
    /// of every edge that can be kept and NaN elsewhere. Those are found by a first ranking
    /// on [`exp_poly`] (relative error below [`APPROX_EXP_ERROR`]), then only they pay for
    /// `exp`: with `a` the approximate and `e` the exact weights and `a*` the `keep`-th
    /// largest `a`, the `keep`-th largest `e` is at least `a* / (1 + d)`, so every edge with
    /// `e >= e* / TIE_BAND` has `a >= a* (1 - d) / ((1 + d) TIE_BAND) >= a* (1 - 3d) /
    /// TIE_BAND`, the candidates' test. The other classes, and every class of a small graph
    /// (fewer than `APPROX_FROM_COLS` columns, or at most twice as many as rows), get every
    /// weight.
    fn assign_classes(&mut self, env: &Env, expert: &impl Fn(usize) -> bool) {
        let keep = self.rows.len();
        self.classes.clear();
        self.omega.clear();
        self.class_of.clear();
        self.class_edges.clear();
        self.class_full.clear();
        self.first_row.clear();
        for (r, row) in self.rows.iter().enumerate() {
            let key = (row.start, row.time, row.range, env.robot(row.robot).speed);
            let class = match self.classes.iter().position(|k| *k == key) {
                Some(class) => class,
                None => {
                    self.classes.push(key);
                    self.class_full.push(false);
                    self.first_row.push(r);
                    self.classes.len() - 1
                }
            };
            self.class_of.push(class);
            if !expert(r) {
                self.class_full[class] = true;
            }
        }
        let neg_inv_alpha = -1.0 / env.alpha;
        // The ranking pays for itself only when most columns are dropped (measured: below
        // these sizes its extra passes cost more than the `exp` calls it saves).
        let cols = self.open.len();
        if cols < APPROX_FROM_COLS || cols <= 2 * keep {
            self.class_full.fill(true);
        }
        if self.class_full.iter().any(|full| !full) {
            self.open_facts.fill(env, &self.open);
        }
        for class in 0..self.classes.len() {
            let row = &self.rows[self.first_row[class]];
            let at = self.omega.len();
            if self.class_full[class] {
                self.omega.extend(
                    self.open
                        .iter()
                        .map(|&i| expert_edge(env, row, i).unwrap_or(f64::NAN)),
                );
                let edges = self.omega[at..].iter().filter(|w| !w.is_nan()).count();
                self.class_edges.push(edges);
                continue;
            }
            // The approximate weights first (NaN: no edge), with the arithmetic and edge test
            // of `expert_edge`, over the open tasks' facts in columns: a loop that vectorises.
            let (q, s, range) = (row.start, row.time, row.range);
            let speed = env.robot(row.robot).speed;
            self.omega.resize(at + cols, 0.0);
            let mut outside = false;
            let facts = &self.open_facts;
            let (xs, ys) = (&facts.x[..cols], &facts.y[..cols]);
            let (deadlines, to_depots) = (&facts.deadline[..cols], &facts.to_depot[..cols]);
            let out = &mut self.omega[at..at + cols];
            for c in 0..cols {
                let (dx, dy) = (q.x - xs[c], q.y - ys[c]);
                let d = (dx * dx + dy * dy).sqrt();
                let f = s + d / speed;
                let l = range - d - to_depots[c];
                let e = f * neg_inv_alpha;
                // As `expert_edge`: no edge if late (NaN facts are not late) or l < 0.
                let late = f > deadlines[c];
                let edge = !late & (l >= 0.0);
                // e <= 0 always: s >= 0, d >= 0 and speeds are validated > 0 (a test for
                // e > 0 here too cost 3-6 % of the decision).
                outside |= edge & (e < -1.0);
                out[c] = if edge { l * exp_poly(e) } else { f64::NAN };
            }
            let omega = &mut self.omega[at..];
            if outside {
                // An exponent below -1 (never: f <= deadline <= alpha): every weight exact.
                for (w, &i) in omega.iter_mut().zip(&self.open) {
                    *w = expert_edge(env, row, i).unwrap_or(f64::NAN);
                }
                self.class_edges
                    .push(omega.iter().filter(|w| !w.is_nan()).count());
                continue;
            }
            self.ranked.clear();
            self.ranked
                .extend(omega.iter().copied().filter(|w| !w.is_nan()));
            let edges = self.ranked.len();
            self.class_edges.push(edges);
            let lo = if edges > keep {
                let (_, &mut threshold, _) = self
                    .ranked
                    .select_nth_unstable_by(keep - 1, |a, b| b.total_cmp(a));
                threshold * (1.0 - 3.0 * APPROX_EXP_ERROR) / TIE_BAND
            } else {
                f64::NEG_INFINITY
            };
            for (w, &i) in omega.iter_mut().zip(&self.open) {
                if !w.is_nan() {
                    *w = if *w >= lo {
                        expert_edge(env, row, i).unwrap_or(f64::NAN)
                    } else {
                        f64::NAN
                    };
                }
            }
        }
    }

    /// `build_graph` with the expert's own weight (`|omega, _, _| omega`), the same graph bit
    /// for bit, with the kept edges chosen once per class of rows rather than once per row.
    ///
    /// Within a class every row has the same expert weights `om`; a row's weights are `om`
    /// times its tie-break factors, each in [1, 1 + 1e-9). With `om*` the class's K-th largest
    /// `om` (K = the number of rows), an edge with `om > om* (1 + 2e-9)` outweighs, in every
    /// row, each edge with `om <= om*`, so only the fewer than K edges above `om*` can outrank
    /// it: it is kept. An edge with `om < om* / (1 + 2e-9)` is outweighed by all the K or more
    /// edges with `om >= om*`: it is dropped. (The margin 2e-9 covers the rounding of the
    /// products by far.) So each row keeps the sure edges and the heaviest of the few in the
    /// band between, ranked as `build_graph` ranks them (weight, then column).
    pub fn build_expert_graph(&mut self, env: &Env) {
        self.build_mixed_graph(env, |_| true, |omega, _, _| omega);
    }

    /// [`Workspace::build_graph`] where the rows with `expert(row)` weigh the expert incentive
    /// (their `weight` is not called) and keep their edges by class as
    /// [`Workspace::build_expert_graph`] does; the other rows as `build_graph` with `weight`.
    /// The same graph, bit for bit, as `build_graph` with a `weight` that returns the expert
    /// weight on the expert rows (a residual policy: corrections on the cropped rows, the
    /// expert on the rest).
    pub fn build_mixed_graph(
        &mut self,
        env: &Env,
        expert: impl Fn(usize) -> bool,
        mut weight: impl FnMut(f64, usize, usize) -> f64,
    ) {
        let keep = self.rows.len();
        let cols = self.open.len();
        self.graph.reset(cols);
        self.assign_classes(env, &expert);
        self.picks.clear();
        self.picks_at.clear();
        // The sure and band columns of each class, needed by expert rows only.
        let classes = if (0..keep).any(&expert) {
            self.classes.len()
        } else {
            0
        };
        for class in 0..classes {
            let omega = &self.omega[class * cols..(class + 1) * cols];
            // Every edge that can be kept has its exact weight (`assign_classes`).
            self.ranked.clear();
            self.ranked
                .extend(omega.iter().copied().filter(|w| !w.is_nan()));
            let edges = self.class_edges[class];
            let at = self.picks.len();
            let (mut sure, mut band) = (0, 0);
            if edges > keep {
                let (_, &mut threshold, _) = self
                    .ranked
                    .select_nth_unstable_by(keep - 1, |a, b| b.total_cmp(a));
                let (hi, lo) = (threshold * TIE_BAND, threshold / TIE_BAND);
                for (c, &om) in omega.iter().enumerate() {
                    if om > hi {
                        self.picks.push(c as u32);
                        sure += 1;
                    }
                }
                for (c, &om) in omega.iter().enumerate() {
                    if om <= hi && om >= lo {
                        self.picks.push(c as u32);
                        band += 1;
                    }
                }
            }
            self.picks_at.push((at, sure, band, edges));
        }
        for (r, row) in self.rows.iter().enumerate() {
            let class = self.class_of[r];
            let omega = &self.omega[class * cols..(class + 1) * cols];
            self.graph.push_row();
            if !expert(r) {
                self.candidates.clear();
                for (c, (&i, &om)) in self.open.iter().zip(omega).enumerate() {
                    if !om.is_nan() {
                        let w = weight(om, r, c) * tie_break(row.robot, i);
                        self.candidates.push((w, c));
                    }
                }
                keep_heaviest(&mut self.candidates, keep);
                for &(w, c) in &self.candidates {
                    self.graph.push_edge(c, w);
                }
                continue;
            }
            let (at, sure, band, edges) = self.picks_at[class];
            let w = |c: usize| omega[c] * tie_break(row.robot, self.open[c]);
            if edges <= keep {
                for (c, om) in omega.iter().enumerate() {
                    if !om.is_nan() {
                        self.graph.push_edge(c, w(c));
                    }
                }
                continue;
            }
            // The band's heaviest `keep - sure`, ranked as in `build_graph`.
            self.candidates.clear();
            self.candidates.extend(
                self.picks[at + sure..at + sure + band]
                    .iter()
                    .map(|&c| (w(c as usize), c as usize)),
            );
            keep_heaviest(&mut self.candidates, keep - sure);
            // Sure columns and chosen band columns, merged in column order.
            let sure_cols = &self.picks[at..at + sure];
            let (mut i, mut j) = (0, 0);
            while i < sure_cols.len() || j < self.candidates.len() {
                let next_sure = sure_cols.get(i).map(|&c| c as usize);
                let next_band = self.candidates.get(j).copied();
                match (next_sure, next_band) {
                    (Some(c), Some((_, b))) if c < b => {
                        self.graph.push_edge(c, w(c));
                        i += 1;
                    }
                    (Some(c), None) => {
                        self.graph.push_edge(c, w(c));
                        i += 1;
                    }
                    (_, Some((wb, b))) => {
                        self.graph.push_edge(b, wb);
                        j += 1;
                    }
                    (None, None) => break,
                }
            }
        }
    }

    /// The start of a decision taken from the deciding robot's own row (the ONNX policies, the
    /// trainer's recorder): false when there is no feasible task; else the rows built
    /// ([`Workspace::build_rows`]) and whether the deciding robot has its row.
    pub fn own_decision(&mut self, view: &View<'_>) -> bool {
        if self.feasible.is_empty() {
            return false;
        }
        self.build_rows(view);
        self.own_row
    }

    /// Solves the matching and returns the deciding robot's matched task if its weight is > 0.
    pub fn own_match(&mut self) -> Option<u32> {
        if !self.own_row {
            return None;
        }
        let col = self.matcher.solve(&self.graph).first().copied().flatten()?;
        let w = self.graph.weight(0, col)?;
        (w > 0.0).then(|| self.open[col])
    }
}

/// Keeps the `k` heaviest of `candidates` (weight, column), ties by the lower column, in
/// column order (they are given in column order).
fn keep_heaviest(candidates: &mut Vec<(f64, usize)>, k: usize) {
    if candidates.len() <= k {
        return;
    }
    if k > 0 {
        let heavier = |a: &(f64, usize), b: &(f64, usize)| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1));
        candidates.select_nth_unstable_by(k - 1, heavier);
    }
    candidates.truncate(k);
    candidates.sort_unstable_by_key(|&(_, c)| c);
}

/// BiG-MRTA (SPEC 4.1): expert incentive, tie-break, maximum weight matching.
#[derive(Debug, Default)]
pub struct Expert;

impl Policy for Expert {
    fn name(&self) -> &str {
        "expert"
    }

    fn choose(&mut self, view: &View<'_>, ws: &mut Workspace) -> Option<u32> {
        if ws.feasible.is_empty() {
            return None;
        }
        ws.build_rows(view);
        ws.build_expert_graph(view.env);
        ws.own_match()
    }
}

/// Feas-Rnd (SPEC 4.3): a uniformly random feasible task, from the robot's own stream.
#[derive(Debug)]
pub struct FeasRnd {
    rng: StableRng,
}

impl FeasRnd {
    pub fn new(seed: u64, robot: u32) -> Self {
        FeasRnd {
            rng: StableRng::new(seed, Stream::Robot(robot)),
        }
    }
}

impl Policy for FeasRnd {
    fn name(&self) -> &str {
        "feas-rnd"
    }

    /// Draws once per decision that has a feasible task, none otherwise.
    fn choose(&mut self, _view: &View<'_>, ws: &mut Workspace) -> Option<u32> {
        if ws.feasible.is_empty() {
            return None;
        }
        let n = ws.feasible.len() as u64;
        Some(ws.feasible[self.rng.below(n) as usize])
    }
}

/// When robot r decides: where a wait would end, and whether a release event is pending.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pending {
    /// The earliest pending event time strictly later than now; without one, a wait becomes a
    /// retirement (SPEC 2).
    pub wait_until: Option<f64>,
    /// A release event is pending (SPEC 7.2).
    pub release: bool,
}

/// A policy that proposes from a script, one entry per decision (then nothing): hand-made
/// scenarios in tests drive robots with it.
#[derive(Debug, Default)]
pub struct Scripted(pub std::collections::VecDeque<Option<u32>>);

impl Scripted {
    pub fn new(script: Vec<Option<u32>>) -> Self {
        Scripted(script.into())
    }
}

impl Policy for Scripted {
    fn name(&self) -> &str {
        "script"
    }

    fn choose(&mut self, _view: &View<'_>, _ws: &mut Workspace) -> Option<u32> {
        self.0.pop_front().flatten()
    }
}

/// The rule of SPEC 4 that turns robot r's proposal into an action. A proposed task that is
/// not feasible counts as no task. A home robot without a feasible task retires, unless a
/// release event is pending: then it waits (SPEC 7.2).
pub fn resolve(
    env: &Env,
    r: u32,
    own: &RobotState,
    feasible: &[u32],
    proposal: Option<u32>,
    pending: Pending,
) -> Action {
    if let Some(i) = proposal {
        if feasible.binary_search(&i).is_ok() {
            return Action::Task(i);
        }
    }
    let home = is_home(env, r, own);
    let wait = || match pending.wait_until {
        Some(until) => Action::Wait { until },
        None => Action::Retire,
    };
    match (home, feasible.is_empty()) {
        (false, _) => Action::Depot,
        (true, false) => wait(),
        (true, true) if pending.release => wait(),
        (true, true) => Action::Retire,
    }
}

/// The policies every build knows by name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BuiltinPolicy {
    Expert,
    FeasRnd,
}

impl BuiltinPolicy {
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "expert" | "big-mrta" => Some(BuiltinPolicy::Expert),
            "feas-rnd" => Some(BuiltinPolicy::FeasRnd),
            _ => None,
        }
    }

    /// The policy instance for robot `k` under the run's `seed`.
    pub fn instantiate(self, seed: u64, k: u32) -> Box<dyn Policy> {
        match self {
            BuiltinPolicy::Expert => Box::new(Expert),
            BuiltinPolicy::FeasRnd => Box::new(FeasRnd::new(seed, k)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::local::{LocalEngine, Quiet};
    use crate::preset::Preset;
    use crate::robot::RobotBrain;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Arc;

    /// The graph's rows as (column, weight bits).
    fn edges(g: &Bigraph) -> Vec<Vec<(usize, u64)>> {
        (0..g.rows())
            .map(|r| g.edges(r).map(|(c, w)| (c, w.to_bits())).collect())
            .collect()
    }

    /// Decides as the expert, after checking at every decision that the expert's graph by
    /// class equals `build_graph` with the expert weight, and the mixed graph (some rows
    /// corrected) equals `build_graph` with the same weights.
    struct Check {
        graphs: Arc<AtomicUsize>,
        banded: Arc<AtomicUsize>,
    }

    impl Policy for Check {
        fn name(&self) -> &str {
            "check"
        }
        fn choose(&mut self, view: &View<'_>, ws: &mut Workspace) -> Option<u32> {
            if ws.feasible.is_empty() {
                return None;
            }
            ws.build_rows(view);
            // Mixed: every third row corrected (by a factor per column), the rest expert.
            let corrected = |r: usize| r % 3 == 1;
            let scale = |omega: f64, r: usize, c: usize| {
                if corrected(r) {
                    omega * (1.0 + 0.01 * (c % 7) as f64)
                } else {
                    omega
                }
            };
            ws.build_graph(view.env, scale);
            let want = edges(&ws.graph);
            ws.build_mixed_graph(view.env, |r| !corrected(r), scale);
            assert_eq!(
                edges(&ws.graph),
                want,
                "mixed: t = {}, robot {}",
                view.t,
                view.me
            );
            ws.build_graph(view.env, |omega, _, _| omega);
            let want = edges(&ws.graph);
            ws.build_expert_graph(view.env);
            assert_eq!(edges(&ws.graph), want, "t = {}, robot {}", view.t, view.me);
            self.graphs.fetch_add(1, Ordering::Relaxed);
            let keep = ws.rows.len();
            // A band with more edges than places: the per-row ranking was exercised.
            if ws
                .picks_at
                .iter()
                .any(|&(_, sure, band, _)| band > keep - sure)
            {
                self.banded.fetch_add(1, Ordering::Relaxed);
            }
            ws.own_match()
        }
    }

    /// Whole episodes of both presets (tasks in threes with the same facts too: exact ties
    /// of the expert weight, resolved by the tie-break and then the column), every robot
    /// deciding with `policy()`.
    fn run_checked_episodes(policy: impl Fn() -> Box<dyn Policy>) {
        for (preset, tasks, robots, seed, twins) in [
            (Preset::Bigcam, 60, 6, 1, false),
            (Preset::Bigcam, 120, 20, 2, false),
            (Preset::Capamtd, 100, 13, 3, false),
            (Preset::Bigcam, 90, 12, 4, true),
            (Preset::Capamtd, 60, 20, 5, true),
        ] {
            let mut s = preset.generate(tasks, robots, seed);
            if twins {
                for i in 0..s.tasks.len() {
                    let from = s.tasks[i - i % 3].clone();
                    s.tasks[i] = from;
                }
            }
            let env = crate::env::Env::new(&s);
            let brains = (0..robots)
                .map(|k| RobotBrain::new(&env, k, policy()))
                .collect();
            let mut engine = LocalEngine::new(&env, brains);
            let mut steps = 0;
            while engine.step(&mut Quiet) {
                steps += 1;
                assert!(steps < 100_000, "the episode ends");
            }
        }
    }

    #[test]
    fn the_expert_and_mixed_graphs_by_class_are_build_graph_bit_for_bit() {
        let (graphs, banded) = (Arc::new(AtomicUsize::new(0)), Arc::new(AtomicUsize::new(0)));
        run_checked_episodes(|| {
            Box::new(Check {
                graphs: Arc::clone(&graphs),
                banded: Arc::clone(&banded),
            })
        });
        let (graphs, banded) = (
            graphs.load(Ordering::Relaxed),
            banded.load(Ordering::Relaxed),
        );
        assert!(graphs > 500, "{graphs} graphs compared");
        assert!(banded > 50, "only {banded} graphs had a band to rank");
    }

    /// Decides as the expert, after checking that the dense searches and the sparse ones
    /// match the expert's graph alike wherever its rows share their columns.
    struct DenseCheck {
        shared: Arc<AtomicUsize>,
    }

    impl Policy for DenseCheck {
        fn name(&self) -> &str {
            "dense-check"
        }
        fn choose(&mut self, view: &View<'_>, ws: &mut Workspace) -> Option<u32> {
            if ws.feasible.is_empty() {
                return None;
            }
            ws.build_rows(view);
            ws.build_expert_graph(view.env);
            if Matcher::has_shared_columns(&ws.graph) {
                let sparse = Matcher::with_dense(false).solve(&ws.graph).to_vec();
                let dense = Matcher::with_dense(true).solve(&ws.graph).to_vec();
                assert_eq!(dense, sparse, "t = {}, robot {}", view.t, view.me);
                self.shared.fetch_add(1, Ordering::Relaxed);
            }
            ws.own_match()
        }
    }

    /// On every decision of whole episodes, the dense searches give the sparse searches'
    /// matching.
    #[test]
    fn the_dense_searches_match_as_the_sparse_ones_in_episodes() {
        let shared = Arc::new(AtomicUsize::new(0));
        run_checked_episodes(|| {
            Box::new(DenseCheck {
                shared: Arc::clone(&shared),
            })
        });
        let shared = shared.load(Ordering::Relaxed);
        assert!(shared > 50, "only {shared} graphs with shared columns");
    }

    /// The ranking exponential is within its stated error on [-1, 0] (where every expert
    /// exponent lies), with margin.
    #[test]
    fn exp_poly_is_within_its_bound() {
        let n = 200_000;
        let worst = (0..=n)
            .map(|k| -(k as f64) / n as f64)
            .map(|x| ((exp_poly(x) - x.exp()) / x.exp()).abs())
            .fold(0.0, f64::max);
        assert!(
            worst < APPROX_EXP_ERROR / 4.0,
            "worst relative error {worst:e}"
        );
        assert!(worst > 0.0, "a polynomial, not exp");
    }
}
