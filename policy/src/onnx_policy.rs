//! The `Policy` of an ONNX file (SPEC 4.2): an incentive policy weights the bigraph's edges and
//! the core's tie-break and matching decide; a direct policy scores the depot and the tasks and
//! the best allowed entry wins. A decision whose model output is unusable falls back to the
//! expert rule, is counted, and warns once per robot.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use mrta_common::decision::{expert_edge, Expert, Policy, View, Workspace};
use mrta_common::env::Env;
use mrta_common::knowledge::Knowledge;
use mrta_common::rng::{StableRng, Stream};
use tract_onnx::prelude::*;

use crate::contract::{Kind, Output};
use crate::features::Features;
use crate::model::LoadedModel;

/// Greedy or stochastic use of a policy's outputs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sampling {
    /// Draw instead of taking the mean (incentive) or the argmax (direct).
    pub sample: bool,
    /// With `sample`: the probability, per decision, of drawing (exploring) rather than acting
    /// greedily (epsilon-greedy, as in the BiG-CAM paper). 1 = always draw.
    pub epsilon: f64,
}

impl Default for Sampling {
    fn default() -> Self {
        Sampling {
            sample: false,
            epsilon: 1.0,
        }
    }
}

/// One robot's instance of a loaded policy.
pub struct OnnxPolicy {
    model: Arc<LoadedModel>,
    name: String,
    robot: u32,
    state: Option<TypedSimpleState>,
    features: Features,
    sampling: Sampling,
    rng: StableRng,
    /// Chosen weight per (model robot row, model task row), `r * t + c`.
    weights: Vec<f64>,
    /// Bigraph row / column (after the crop) -> model row.
    row_map: Vec<usize>,
    col_map: Vec<usize>,
    fallbacks: u64,
    warned: bool,
    /// Shared by every instance of one `PolicySpec`: the run's total.
    total: Arc<AtomicU64>,
    /// `mrta policy bench --policy`: where each decision's stage times go, and the last
    /// inference's (features, inference) seconds.
    stages: Option<Arc<Mutex<StageTimes>>>,
    last_infer: Option<(f64, f64)>,
}

/// The stage times of the decisions that ran the model (`mrta policy bench --policy`), seconds,
/// one entry per decision in each.
#[derive(Debug, Default, Clone)]
pub struct StageTimes {
    /// Choosing the fed rows (the crop) and building the input tensors.
    pub features: Vec<f64>,
    /// The model's run (tract).
    pub inference: Vec<f64>,
    /// With `repeat` > 0: each decision's inference run `repeat` more times on the same
    /// inputs right after it, one entry per run.
    pub warm: Vec<f64>,
    pub repeat: usize,
    /// From the outputs to the choice: the weights and the matching (incentive), or the
    /// masked argmax / draw (direct).
    pub select: Vec<f64>,
    /// With `by_node` set: each node of the plan, its seconds over every run (in plan order,
    /// with its operator's name), from timing each node's evaluation.
    pub by_node: Option<Vec<NodeTime>>,
}

/// One plan node's time (`StageTimes::by_node`).
#[derive(Debug, Clone)]
pub struct NodeTime {
    pub node: String,
    pub op: String,
    pub seconds: f64,
    pub runs: u64,
}

impl std::fmt::Debug for OnnxPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnnxPolicy")
            .field("name", &self.name)
            .field("robot", &self.robot)
            .field("sampling", &self.sampling)
            .field("fallbacks", &self.fallbacks)
            .finish_non_exhaustive()
    }
}

/// An output as `len` f32 values, or `None` when it is not plain f32 data of that length.
fn f32s(value: &TValue, len: usize) -> Option<&[f32]> {
    value
        .try_as_plain_ram()
        .and_then(|v| v.as_slice::<f32>())
        .ok()
        .filter(|s| s.len() == len)
}

/// A standard normal draw (Box-Muller, one of the pair), from the stable stream.
pub fn normal(rng: &mut StableRng) -> f64 {
    let u1 = 1.0 - rng.unit(); // (0, 1]
    let u2 = rng.unit();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A draw from the LogNormal whose mean is `mean` and standard deviation `std`.
pub fn lognormal(rng: &mut StableRng, mean: f64, std: f64) -> f64 {
    let s2 = (1.0 + (std / mean).powi(2)).ln();
    let mu = mean.ln() - 0.5 * s2;
    (mu + s2.sqrt() * normal(rng)).exp()
}

/// The softmax of a direct policy's `scores` over its allowed entries (the depot and the fed
/// feasible tasks; docs/policy-contract.md, "How this build uses the outputs"): what the deployed
/// policy draws from with `--sample`, and what PPO's rollouts draw from and take the
/// log-probability of, so that the two agree bit for bit. Entries not allowed have probability 0.
#[derive(Clone, Copy, Debug)]
pub struct MaskedSoftmax<'a, F> {
    scores: &'a [f32],
    allowed: F,
    /// The largest allowed score: every weight is `exp(score - top)`.
    top: f64,
    /// The sum of the allowed weights, in index order.
    total: f64,
}

impl<'a, F: Fn(usize) -> bool> MaskedSoftmax<'a, F> {
    /// The softmax over the entries `e` of `scores` with `allowed(e)`; `None` when the largest
    /// allowed score is not finite (no entry allowed, or one scored +inf): nothing to draw from.
    pub fn new(scores: &'a [f32], allowed: F) -> Option<Self> {
        let top = (0..scores.len())
            .filter(|&e| allowed(e))
            .map(|e| f64::from(scores[e]))
            .fold(f64::NEG_INFINITY, f64::max);
        if !top.is_finite() {
            return None;
        }
        let mut softmax = MaskedSoftmax {
            scores,
            allowed,
            top,
            total: 0.0,
        };
        softmax.total = softmax.entries().map(|e| softmax.weight(e)).sum();
        Some(softmax)
    }

    /// The allowed entries, ascending.
    fn entries(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.scores.len()).filter(|&e| (self.allowed)(e))
    }

    /// The unnormalised probability of entry `e`.
    fn weight(&self, e: usize) -> f64 {
        (f64::from(self.scores[e]) - self.top).exp()
    }

    /// The log-probability of entry `e`, `score - top - ln(total)`; -inf when not allowed.
    pub fn log_prob(&self, e: usize) -> f64 {
        if e >= self.scores.len() || !(self.allowed)(e) {
            return f64::NEG_INFINITY;
        }
        (f64::from(self.scores[e]) - self.top) - self.total.ln()
    }

    /// A draw with one `unit()` of `rng`: u = unit() * total, cumulative in index order.
    pub fn draw(&self, rng: &mut StableRng) -> usize {
        let mut u = rng.unit() * self.total;
        let mut drawn = 0;
        for e in self.entries() {
            let p = self.weight(e);
            drawn = e;
            if u < p {
                break;
            }
            u -= p;
        }
        drawn
    }
}

impl OnnxPolicy {
    pub fn new(
        model: Arc<LoadedModel>,
        name: String,
        seed: u64,
        robot: u32,
        sampling: Sampling,
        total: Arc<AtomicU64>,
    ) -> Self {
        let mut features = Features::default();
        features.share_td(Arc::clone(&model.td));
        OnnxPolicy {
            model,
            name,
            robot,
            state: None,
            features,
            sampling,
            rng: StableRng::new(seed, Stream::Robot(robot)),
            weights: Vec::new(),
            row_map: Vec::new(),
            col_map: Vec::new(),
            fallbacks: 0,
            warned: false,
            total,
            stages: None,
            last_infer: None,
        }
    }

    /// Records each later decision's stage times in `stages` (benchmarks).
    pub fn time_stages(&mut self, stages: Arc<Mutex<StageTimes>>) {
        self.stages = Some(stages);
    }

    /// Runs the model on this decision's inputs.
    fn infer(&mut self, view: &View<'_>, ws: &Workspace) -> TractResult<TVec<TValue>> {
        let start = self.stages.as_ref().map(|_| Instant::now());
        let mut inputs: TVec<TValue> = tvec![];
        for &input in &self.model.interface.inputs {
            inputs.push(self.features.tensor(input, view, ws)?.into_tvalue());
        }
        let built = start.map(|s| s.elapsed().as_secs_f64());
        let state = match &mut self.state {
            Some(s) => s,
            None => self.state.insert(self.model.spawn()?),
        };
        let profile = self.stages.as_ref().is_some_and(|s| {
            s.lock()
                .unwrap_or_else(|e| e.into_inner())
                .by_node
                .is_some()
        });
        let repeat = self
            .stages
            .as_ref()
            .map_or(0, |s| s.lock().unwrap_or_else(|e| e.into_inner()).repeat);
        let again = (repeat > 0).then(|| inputs.clone());
        let out = if profile {
            let stages = self.stages.as_ref().map(Arc::clone);
            state.run_plan_with_eval(inputs, move |ctx, op_state, node, input| {
                let t = Instant::now();
                let out = tract_onnx::tract_core::plan::eval(ctx, op_state, node, input);
                let took = t.elapsed().as_secs_f64();
                if let Some(stages) = &stages {
                    let mut st = stages.lock().unwrap_or_else(|e| e.into_inner());
                    let nodes = st.by_node.get_or_insert_with(Vec::new);
                    if nodes.len() <= node.id {
                        nodes.resize(
                            node.id + 1,
                            NodeTime {
                                node: String::new(),
                                op: String::new(),
                                seconds: 0.0,
                                runs: 0,
                            },
                        );
                    }
                    let n = &mut nodes[node.id];
                    if n.runs == 0 {
                        n.node = node.name.clone();
                        n.op = node.op().name().to_string();
                    }
                    n.seconds += took;
                    n.runs += 1;
                }
                out
            })
        } else {
            state.run(inputs)
        };
        if let (Some(start), Some(built)) = (start, built) {
            self.last_infer = Some((built, start.elapsed().as_secs_f64() - built));
        }
        if let (Some(inputs), Some(stages)) = (again, &self.stages) {
            let mut warm = Vec::with_capacity(repeat);
            for _ in 0..repeat {
                let t = Instant::now();
                state.run(inputs.clone())?;
                warm.push(t.elapsed().as_secs_f64());
            }
            stages
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .warm
                .extend(warm);
        }
        out
    }

    /// Counts the fallback, warns the first time, and decides by the expert rule.
    fn fallback(&mut self, view: &View<'_>, ws: &mut Workspace, why: &str) -> Option<u32> {
        self.fallbacks += 1;
        self.total.fetch_add(1, Ordering::Relaxed);
        if !self.warned {
            self.warned = true;
            tracing::warn!(
                robot = self.robot,
                policy = %self.name,
                time = view.t,
                "{why}: this decision (and any later one like it, counted in the result's \
                 `fallbacks`) falls back to the expert rule"
            );
        }
        Expert.choose(view, ws)
    }

    fn explore(&mut self) -> bool {
        self.sampling.sample && self.rng.unit() < self.sampling.epsilon
    }

    fn incentive(&mut self, view: &View<'_>, ws: &mut Workspace) -> Option<u32> {
        let outputs = match self.infer(view, ws) {
            Ok(o) => o,
            Err(e) => return self.fallback(view, ws, &format!("inference failed: {e:#}")),
        };
        let explore = self.explore();
        let (t, r) = (self.features.t, self.features.r);
        let Some(mean_ix) = self.model.weight_mean() else {
            return self.fallback(view, ws, "the model has no weight_mean");
        };
        let mean = match f32s(&outputs[mean_ix], r * t) {
            Some(s) => s,
            _ => return self.fallback(view, ws, "weight_mean is not [1, R, T] f32"),
        };
        let std = match (explore, self.model.weight_std()) {
            (true, Some(ix)) => match f32s(&outputs[ix], r * t) {
                Some(s) => Some(s),
                _ => return self.fallback(view, ws, "weight_std is not [1, R, T] f32"),
            },
            _ => None,
        };
        self.weights.clear();
        self.weights.resize(r * t, f64::NAN);
        let mut bad: Option<(f64, u32, u32)> = None;
        'rows: for (a, &ri) in self.features.robot_rows.iter().enumerate() {
            let row = &ws.rows[ri];
            for (b, &c) in self.features.task_cols.iter().enumerate() {
                let task = ws.open[c];
                if expert_edge(view.env, row, task).is_none() {
                    continue;
                }
                let k = a * t + b;
                let m = f64::from(mean[k]);
                let w = match std {
                    Some(s) if m.is_finite() && m > 0.0 => {
                        let s = f64::from(s[k]);
                        if s.is_finite() && s >= 0.0 {
                            lognormal(&mut self.rng, m, s)
                        } else {
                            s
                        }
                    }
                    _ => m,
                };
                if !(w.is_finite() && w > 0.0) {
                    bad = Some((w, row.robot, task));
                    break 'rows;
                }
                self.weights[k] = w;
            }
        }
        if let Some((w, k, i)) = bad {
            return self.fallback(
                view,
                ws,
                &format!("the policy gave edge (robot {k}, task {i}) the weight {w}"),
            );
        }
        self.features.match_on(
            view,
            ws,
            &self.weights,
            &mut self.row_map,
            &mut self.col_map,
        )
    }

    /// A residual policy (docs/policy-contract.md): `log_factor` corrects the expert incentive
    /// on the fed edges, the rest of the bigraph keeps the expert's weights, one matching over
    /// the whole. Exploring draws each fed feasible edge's log factor from the normal of mean
    /// `log_factor` and standard deviation `log_factor_std`.
    fn residual(&mut self, view: &View<'_>, ws: &mut Workspace) -> Option<u32> {
        let outputs = match self.infer(view, ws) {
            Ok(o) => o,
            Err(e) => return self.fallback(view, ws, &format!("inference failed: {e:#}")),
        };
        let explore = self.explore();
        let (t, r) = (self.features.t, self.features.r);
        let Some(ix) = self.model.output(Output::LogFactor) else {
            return self.fallback(view, ws, "the model has no log_factor");
        };
        let mean = match f32s(&outputs[ix], r * t) {
            Some(s) => s,
            _ => return self.fallback(view, ws, "log_factor is not [1, R, T] f32"),
        };
        let std = match (explore, self.model.output(Output::LogFactorStd)) {
            (true, Some(ix)) => match f32s(&outputs[ix], r * t) {
                Some(s) => Some(s),
                _ => return self.fallback(view, ws, "log_factor_std is not [1, R, T] f32"),
            },
            _ => None,
        };
        self.weights.clear();
        self.weights.resize(r * t, 0.0);
        let mut bad: Option<(f64, u32, u32)> = None;
        'rows: for (a, &ri) in self.features.robot_rows.iter().enumerate() {
            let row = &ws.rows[ri];
            for (b, &c) in self.features.task_cols.iter().enumerate() {
                let task = ws.open[c];
                if expert_edge(view.env, row, task).is_none() {
                    continue;
                }
                let k = a * t + b;
                let m = f64::from(mean[k]);
                let z = match std {
                    Some(s) if m.is_finite() => {
                        let s = f64::from(s[k]);
                        if s.is_finite() && s >= 0.0 {
                            m + s * normal(&mut self.rng)
                        } else {
                            s
                        }
                    }
                    _ => m,
                };
                if !z.is_finite() {
                    bad = Some((z, row.robot, task));
                    break 'rows;
                }
                self.weights[k] = z;
            }
        }
        if let Some((z, k, i)) = bad {
            return self.fallback(
                view,
                ws,
                &format!("the policy gave edge (robot {k}, task {i}) the log factor {z}"),
            );
        }
        self.features.match_residual(view, ws, &self.weights)
    }

    fn direct(&mut self, view: &View<'_>, ws: &mut Workspace) -> Option<u32> {
        let outputs = match self.infer(view, ws) {
            Ok(o) => o,
            Err(e) => return self.fallback(view, ws, &format!("inference failed: {e:#}")),
        };
        let explore = self.explore();
        let t = self.features.t;
        let Some(ix) = self.model.scores() else {
            return self.fallback(view, ws, "the model has no scores");
        };
        let scores = match f32s(&outputs[ix], t + 1) {
            Some(s) => s,
            _ => return self.fallback(view, ws, "scores is not [1, T + 1] f32"),
        };
        // Allowed: the depot (entry 0) and the feasible tasks among the rows fed.
        let cols = &self.features.task_cols;
        let allowed = |e: usize| e == 0 || ws.feasible.binary_search(&ws.open[cols[e - 1]]).is_ok();
        let mut best = 0;
        let mut top = f64::NEG_INFINITY;
        let mut nan = None;
        for e in (0..=cols.len()).filter(|&e| allowed(e)) {
            let s = f64::from(scores[e]);
            if s.is_nan() {
                nan = Some(e);
                break;
            }
            if s > top || e == 0 {
                top = s;
                best = e;
            }
        }
        if let Some(e) = nan {
            let what = if e == 0 {
                "the depot".to_string()
            } else {
                format!("task {}", ws.open[cols[e - 1]])
            };
            return self.fallback(view, ws, &format!("the policy scored {what} NaN"));
        }
        if explore {
            // Softmax over the allowed entries, drawn with the robot's stream (greedy when the
            // largest allowed score is not finite).
            if let Some(softmax) = MaskedSoftmax::new(&scores[..=cols.len()], allowed) {
                best = softmax.draw(&mut self.rng);
            }
        }
        (best > 0).then(|| ws.open[cols[best - 1]])
    }
}

impl Policy for OnnxPolicy {
    fn name(&self) -> &str {
        &self.name
    }

    fn prepare(&mut self, env: &Env, know: &Knowledge) {
        self.features
            .prepare(&self.model.contract, env, &know.released);
    }

    fn choose(&mut self, view: &View<'_>, ws: &mut Workspace) -> Option<u32> {
        if !ws.own_decision(view) {
            return None;
        }
        let start = self.stages.as_ref().map(|_| Instant::now());
        self.features.select(&self.model.contract, view, ws);
        let selected = start.map(|s| s.elapsed().as_secs_f64());
        self.last_infer = None;
        let choice = match self.model.contract.kind {
            Kind::Incentive => self.incentive(view, ws),
            Kind::Direct => self.direct(view, ws),
            Kind::Residual => self.residual(view, ws),
        };
        if let (Some(start), Some(selected), Some((built, ran)), Some(stages)) =
            (start, selected, self.last_infer, &self.stages)
        {
            let total = start.elapsed().as_secs_f64();
            let mut st = stages.lock().unwrap_or_else(|e| e.into_inner());
            st.features.push(selected + built);
            st.inference.push(ran);
            st.select.push(total - selected - built - ran);
        }
        choice
    }

    fn fallbacks(&self) -> u64 {
        self.fallbacks
    }
}
