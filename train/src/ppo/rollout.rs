//! Seeded rollouts: every robot runs the current network; one episode per scenario.

use super::{PpoConfig, ROLLOUT_SEED};
use crate::backend::Net;
use crate::data::{batch, fixed_contract, Sample};
use crate::imitate::TrainConfig;
use candle_core::{Device, Tensor};
use mrta_common::decision::{expert_edge, Expert, Policy, View, Workspace};
use mrta_common::env::Env;
use mrta_common::local;
use mrta_common::rng::{StableRng, Stream};
use mrta_common::robot::RobotBrain;
use mrta_common::world::World;
use mrta_policy::contract::{Contract, Input, Kind};
use mrta_policy::features::Features;
use mrta_policy::onnx_policy::{lognormal, normal, MaskedSoftmax};
use mrta_policy::td::TdShared;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// splitmix64 of three words.
pub(crate) fn mix(a: u64, b: u64, c: u64) -> u64 {
    let mut z = a ^ b.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ c.wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// One recorded decision of a rollout.
#[derive(Clone, Debug)]
pub struct Step {
    pub robot: u32,
    /// When the robot decided (the decision log's time): ties the step to its decision.
    pub time: f64,
    /// Inputs; direct: `choice` is the drawn entry; incentive: `edges` the weights used on the
    /// fed feasible edges (`edge_mask`), in the network's scale.
    pub sample: Sample,
    /// Whether the decision enters the policy loss (direct: always; incentive: explored).
    pub explored: bool,
    /// Log-probability of the action under the rollout's network.
    pub old_logp: f32,
}

/// One rollout episode: its decisions in order and its completion rate (0..1).
#[derive(Clone, Debug)]
pub struct Rollout {
    pub scenario_seed: u64,
    pub steps: Vec<Step>,
    pub completion: f64,
    /// The expert's completion rate on the same scenario (0..1): the reward's baseline.
    pub expert_completion: f64,
    /// The scenario's number of robots.
    pub robots: u32,
    /// Per step (`steps[j]`): its share of the completion rate, the units its trip delivered
    /// to tasks that were done in time, each over the task's demand and the number of tasks
    /// (see [`delivery_credit`]); over the steps they sum to `completion` when every delivery
    /// was a recorded step's.
    pub credit: Vec<f64>,
}

/// The inputs of a decision, in [`Input::ALL`] order (batch 1, flattened), as `data::Recorder`.
pub(crate) fn inputs_of(f: &Features, view: &View<'_>, ws: &Workspace) -> Vec<Vec<f32>> {
    Input::ALL
        .iter()
        .map(|&input| {
            let mut v = vec![0.0; f.len(input)];
            f.fill(input, view, ws, &mut v);
            v
        })
        .collect()
}

/// The sum over the masked edges of the LogNormal log-density of `w` ([B, R, T] each; mean
/// and std of the LogNormal itself), and the mean entropy per masked edge: [B] each. The
/// entropy is the scale-free part, `ln(2 pi e s2) / 2` (that of `ln w`): the LogNormal's own
/// entropy adds `mu`, the log of the weight's scale, which no decision depends on (the matching
/// is scale-invariant), so a bonus on it would only inflate every weight.
pub fn lognormal_terms(
    mean: &Tensor,
    std: &Tensor,
    w: &Tensor,
    mask: &Tensor,
) -> candle_core::Result<(Tensor, Tensor)> {
    let half_ln_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
    let s2 = ((std / mean)?.sqr()? + 1.0)?.log()?.maximum(1e-6)?;
    let mu = (mean.log()? - (&s2 * 0.5)?)?;
    let lw = w.maximum(1e-12)?.log()?;
    let z = (&lw - &mu)?.sqr()?.broadcast_div(&(&s2 * 2.0)?)?;
    let logpdf = (((lw.neg()? - (s2.log()? * 0.5)?)? - half_ln_2pi)? - z)?;
    let logp = (logpdf * mask)?.sum((1, 2))?;
    let ent = ((s2.log()? * 0.5)? + (0.5 + half_ln_2pi))?;
    let n = mask.sum((1, 2))?.maximum(1.0)?;
    let ent = (ent * mask)?.sum((1, 2))?.broadcast_div(&n)?;
    Ok((logp, ent))
}

/// The residual policy's terms: the sum over the masked edges of the normal log-density of
/// the drawn log factors `z` (mean `mean`, standard deviation `std`; [B, R, T] each), and the
/// mean entropy per masked edge, `ln(2 pi e s2) / 2`: [B] each. (In weight space the draw is a
/// LogNormal around the expert's weight, and this entropy is the scale-free part of its own, as
/// in [`lognormal_terms`].)
pub fn gaussian_terms(
    mean: &Tensor,
    std: &Tensor,
    z: &Tensor,
    mask: &Tensor,
) -> candle_core::Result<(Tensor, Tensor)> {
    let half_ln_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
    let s2 = std.sqr()?.maximum(1e-12)?;
    let d2 = (z - mean)?.sqr()?.broadcast_div(&(&s2 * 2.0)?)?;
    let logpdf = ((s2.log()? * -0.5)? - half_ln_2pi)?.sub(&d2)?;
    let logp = (logpdf * mask)?.sum((1, 2))?;
    let ent = ((s2.log()? * 0.5)? + (0.5 + half_ln_2pi))?;
    let n = mask.sum((1, 2))?.maximum(1.0)?;
    let ent = (ent * mask)?.sum((1, 2))?.broadcast_div(&n)?;
    Ok((logp, ent))
}

/// A direct decision: a draw from the masked softmax of `scores` over the `allowed` entries
/// (the deployed policy's with `--sample`) and its log-probability under that softmax.
pub(crate) fn draw_direct(
    scores: &[f32],
    allowed: impl Fn(usize) -> bool,
    rng: &mut StableRng,
) -> anyhow::Result<(usize, f32)> {
    let softmax = MaskedSoftmax::new(scores, allowed)
        .ok_or_else(|| anyhow::anyhow!("scores of the allowed entries not finite"))?;
    let e = softmax.draw(rng);
    Ok((e, softmax.log_prob(e) as f32))
}

/// The rollout policy of one robot: decides with the network, records each decision.
pub(crate) struct Actor {
    contract: Contract,
    features: Features,
    net: Arc<Mutex<Net>>,
    sink: Arc<Mutex<Vec<Step>>>,
    rng: StableRng,
    robot: u32,
    epsilon: f64,
    own_row: bool,
    weights: Vec<f64>,
    row_map: Vec<usize>,
    col_map: Vec<usize>,
    fallbacks: u64,
}

pub(crate) fn one(
    inputs: &[Vec<f32>],
    t: usize,
    r: usize,
) -> anyhow::Result<HashMap<&'static str, Tensor>> {
    let s = Sample {
        inputs: inputs.to_vec(),
        edges: vec![0.0; r * t],
        edge_mask: vec![0.0; r * t],
        choice: 0,
        expert_choice: 0,
    };
    Ok(batch(&[&s], t, r)?.inputs)
}

pub(crate) fn output(out: &HashMap<String, Tensor>, name: &str) -> anyhow::Result<Tensor> {
    out.get(name)
        .cloned()
        .ok_or_else(|| anyhow::anyhow!("the network has no output {name}"))
}

impl Actor {
    fn forward(&self, inputs: &[Vec<f32>]) -> anyhow::Result<HashMap<String, Tensor>> {
        let (t, r) = (self.features.t, self.features.r);
        let b = one(inputs, t, r)?;
        let mut net = self
            .net
            .lock()
            .map_err(|_| anyhow::anyhow!("rollout network lock poisoned"))?;
        net.forward(&b)
    }

    fn record(&self, step: Step) {
        if let Ok(mut sink) = self.sink.lock() {
            sink.push(step);
        }
    }

    fn direct(&mut self, view: &View<'_>, ws: &mut Workspace) -> anyhow::Result<Option<u32>> {
        let inputs = inputs_of(&self.features, view, ws);
        let out = self.forward(&inputs)?;
        let scores = output(&out, "scores")?.flatten_all()?.to_vec1::<f32>()?;
        let cols = &self.features.task_cols;
        let allowed = |e: usize| e == 0 || ws.feasible.binary_search(&ws.open[cols[e - 1]]).is_ok();
        let (best, old_logp) = draw_direct(&scores[..=cols.len()], allowed, &mut self.rng)?;
        let (t, r) = (self.features.t, self.features.r);
        self.record(Step {
            robot: self.robot,
            time: view.t,
            sample: Sample {
                inputs,
                edges: vec![0.0; r * t],
                edge_mask: vec![0.0; r * t],
                choice: best as u32,
                expert_choice: best as u32,
            },
            explored: true,
            old_logp,
        });
        Ok((best > 0).then(|| ws.open[cols[best - 1]]))
    }

    /// An incentive or residual decision: explored with probability epsilon, when each drawn
    /// fed feasible edge takes a draw (incentive: a LogNormal weight of mean `weight_mean`,
    /// std `weight_std`; residual: a normal log factor of mean `log_factor`, std
    /// `log_factor_std`, rounded to f32 as recorded; with `own_row` only the deciding robot's
    /// row is drawn), else the mean; then the deployed policy's matching (incentive: the crop,
    /// `Features::match_on`; residual: one matching over the whole bigraph with the expert's
    /// weights outside the crop, `Features::match_residual`).
    fn edge_draws(
        &mut self,
        view: &View<'_>,
        ws: &mut Workspace,
        residual: bool,
    ) -> anyhow::Result<Option<u32>> {
        let (mean_name, std_name) = if residual {
            ("log_factor", "log_factor_std")
        } else {
            ("weight_mean", "weight_std")
        };
        let inputs = inputs_of(&self.features, view, ws);
        let out = self.forward(&inputs)?;
        let mean_t = output(&out, mean_name)?;
        let std_t = output(&out, std_name)?;
        let mean = mean_t.flatten_all()?.to_vec1::<f32>()?;
        let std = std_t.flatten_all()?.to_vec1::<f32>()?;
        let explore = self.rng.unit() < self.epsilon;
        let (t, r) = (self.features.t, self.features.r);
        self.weights.clear();
        // Unfed edges: no weight (incentive), no correction (residual).
        self.weights
            .resize(r * t, if residual { 0.0 } else { f64::NAN });
        let mut edges = vec![0.0f32; r * t];
        let mut mask = vec![0.0f32; r * t];
        for (a, &ri) in self.features.robot_rows.iter().enumerate() {
            let row = &ws.rows[ri];
            // Row 0 of the workspace is the deciding robot's when it has one.
            let draw = explore && (!self.own_row || (ri == 0 && ws.own_row));
            for (b, &c) in self.features.task_cols.iter().enumerate() {
                if expert_edge(view.env, row, ws.open[c]).is_none() {
                    continue;
                }
                let k = a * t + b;
                let m = f64::from(mean[k]);
                anyhow::ensure!(m.is_finite() && (residual || m > 0.0), "{mean_name} {m}");
                let s = f64::from(std[k]);
                if draw {
                    anyhow::ensure!(s.is_finite() && s >= 0.0, "{std_name} {s}");
                }
                let (value, edge) = if residual {
                    let z = if draw {
                        (m + s * normal(&mut self.rng)) as f32
                    } else {
                        mean[k]
                    };
                    anyhow::ensure!(z.is_finite(), "log factor {z}");
                    (f64::from(z), z)
                } else {
                    let w = if draw {
                        lognormal(&mut self.rng, m, s)
                    } else {
                        m
                    };
                    anyhow::ensure!(w.is_finite() && w > 0.0, "weight {w}");
                    (w, w as f32)
                };
                self.weights[k] = value;
                edges[k] = edge;
                // The edges the policy drew (all fed ones when not exploring: then the step
                // stays out of the policy loss).
                mask[k] = if draw || !explore { 1.0 } else { 0.0 };
            }
        }
        let old_logp = if explore {
            let dev = &Device::Cpu;
            let x = Tensor::from_slice(&edges, (1, r, t), dev)?;
            let m = Tensor::from_slice(&mask, (1, r, t), dev)?;
            let terms = if residual {
                gaussian_terms
            } else {
                lognormal_terms
            };
            let (lp, _) = terms(&mean_t.detach(), &std_t.detach(), &x, &m)?;
            lp.to_vec1::<f32>()?[0]
        } else {
            0.0
        };
        self.record(Step {
            robot: self.robot,
            time: view.t,
            sample: Sample {
                inputs,
                edges,
                edge_mask: mask,
                choice: 0,
                expert_choice: 0,
            },
            explored: explore,
            old_logp,
        });
        if residual {
            Ok(self.features.match_residual(view, ws, &self.weights))
        } else {
            // The crop and the matching, exactly as onnx_policy.
            Ok(self.features.match_on(
                view,
                ws,
                &self.weights,
                &mut self.row_map,
                &mut self.col_map,
            ))
        }
    }
}

impl Policy for Actor {
    fn name(&self) -> &str {
        "ppo-rollout"
    }

    fn choose(&mut self, view: &View<'_>, ws: &mut Workspace) -> Option<u32> {
        if !ws.own_decision(view) {
            return None;
        }
        self.features.select(&self.contract, view, ws);
        let r = match self.contract.kind {
            Kind::Incentive => self.edge_draws(view, ws, false),
            Kind::Direct => self.direct(view, ws),
            Kind::Residual => self.edge_draws(view, ws, true),
        };
        match r {
            Ok(choice) => choice,
            Err(e) => {
                self.fallbacks += 1;
                tracing::warn!(
                    robot = self.robot,
                    "rollout decision falls back to the expert: {e:#}"
                );
                ws.prepare(view);
                Expert.choose(view, ws)
            }
        }
    }

    fn fallbacks(&self) -> u64 {
        self.fallbacks
    }
}

/// The rollouts `first..first + ppo.episodes` of a run (an iteration's), every robot on `net`.
pub fn rollouts(
    net: &Net,
    config: &TrainConfig,
    ppo: &PpoConfig,
    first: u64,
) -> anyhow::Result<Vec<Rollout>> {
    let shared = Arc::new(Mutex::new(Net::with_weights(net.spec, &net.weights()?)?));
    let (t, r) = (config.tasks, config.robots as usize);
    let mut out = Vec::with_capacity(ppo.episodes);
    for e in 0..ppo.episodes as u64 {
        let n = first + e;
        let scenario_seed = ROLLOUT_SEED + n;
        let (preset, tasks, robots) = ppo.cell(config, n)?;
        let scenario = preset.generate(tasks, robots, scenario_seed);
        let env = Env::new(&scenario);
        let sink = Arc::new(Mutex::new(Vec::new()));
        let draw_seed = mix(ppo.seed, scenario_seed, 0x50_50_4F);
        let td = Arc::new(TdShared::default());
        let brains = (0..env.robots)
            .map(|k| {
                let mut features = Features::with_capacity(r, t);
                features.share_td(td.clone());
                let p: Box<dyn Policy> = Box::new(Actor {
                    contract: fixed_contract(net.kind, t, r, net.spec.task_graph),
                    features,
                    net: shared.clone(),
                    sink: sink.clone(),
                    rng: StableRng::new(draw_seed, Stream::Robot(k)),
                    robot: k,
                    epsilon: ppo.epsilon,
                    own_row: ppo.own_row,
                    weights: Vec::new(),
                    row_map: Vec::new(),
                    col_map: Vec::new(),
                    fallbacks: 0,
                });
                RobotBrain::new(&env, k, p)
            })
            .collect();
        let mut deliveries = Deliveries::new(&env);
        let episode = local::run(&env, brains, &mut deliveries);
        let completion = share_done(&episode);
        // The expert on the same scenario: the per-scenario baseline of the reward.
        let expert = (0..env.robots)
            .map(|k| RobotBrain::new(&env, k, Box::new(Expert)))
            .collect();
        let expert_completion = share_done(&local::run(&env, expert, &mut local::Quiet));
        let steps = match sink.lock() {
            Ok(mut v) => std::mem::take(&mut *v),
            Err(_) => anyhow::bail!("rollout sink lock poisoned"),
        };
        let credit = delivery_credit(&env, &episode, &deliveries.by_event, &steps)?;
        out.push(Rollout {
            scenario_seed,
            steps,
            completion,
            expert_completion,
            robots: env.robots,
            credit,
        });
    }
    Ok(out)
}

/// What each event delivered: the task and the units (the fall of the task's remaining demand
/// over the event; task 0 and 0 units where nothing was delivered).
struct Deliveries {
    before: Vec<u32>,
    by_event: Vec<(u32, u32)>,
}

impl Deliveries {
    fn new(env: &Env) -> Self {
        Deliveries {
            before: env.tasks.iter().map(|t| t.demand).collect(),
            by_event: Vec::new(),
        }
    }
}

impl local::Observer for Deliveries {
    fn event_done(&mut self, world: &World) {
        let mut delivered = (0, 0);
        for (i, (b, &w)) in self.before.iter_mut().zip(&world.remaining).enumerate() {
            if w < *b {
                // One arrival per event, so at most one task's demand falls.
                debug_assert_eq!(delivered, (0, 0), "two deliveries in one event");
                delivered = (i as u32 + 1, *b - w);
            }
            *b = w;
        }
        self.by_event.push(delivered);
    }
}

/// Per step, its share of the episode's completion rate: a robot's delivery at event `n` (its
/// arrival) is its previous decision's, and counts `units / demand / tasks` when the task was
/// done in time (a delivery to a task left unfinished counts nothing). So the credits of
/// all decisions sum to the completion rate; the steps are the decisions the policy made
/// (ties by robot and time, in the log's order).
pub(crate) fn delivery_credit(
    env: &Env,
    episode: &local::Episode,
    by_event: &[(u32, u32)],
    steps: &[Step],
) -> anyhow::Result<Vec<f64>> {
    let log = &episode.decisions;
    anyhow::ensure!(
        by_event.len() == log.len(),
        "{} events observed for {} decisions",
        by_event.len(),
        log.len()
    );
    let tasks = env.tasks.len().max(1) as f64;
    let mut per_decision = vec![0.0; log.len()];
    let mut last_of = vec![None; env.robots as usize];
    for (n, (d, &(task, units))) in log.iter().zip(by_event).enumerate() {
        let k = d.robot as usize;
        if task > 0 {
            let idx = task as usize - 1;
            let prev = last_of[k].ok_or_else(|| {
                anyhow::anyhow!("robot {k} delivered at event {n} before any decision")
            })?;
            if episode.world.done_at[idx].is_some() {
                per_decision[prev] += f64::from(units) / f64::from(env.tasks[idx].demand) / tasks;
            }
        }
        last_of[k] = Some(n);
    }
    let mut credit = Vec::with_capacity(steps.len());
    let mut d = 0;
    for s in steps {
        while d < log.len() && !(log[d].robot == s.robot && log[d].time == s.time) {
            d += 1;
        }
        anyhow::ensure!(
            d < log.len(),
            "robot {}'s step at t = {} is not in the decision log",
            s.robot,
            s.time
        );
        credit.push(per_decision[d]);
        d += 1;
    }
    Ok(credit)
}

/// The share of an episode's tasks done (0..1).
fn share_done(episode: &local::Episode) -> f64 {
    let done = episode.world.done_at.iter().filter(|d| d.is_some()).count();
    done as f64 / episode.world.done_at.len().max(1) as f64
}

/// Generalised advantage estimation over one trajectory that ends after its last step:
/// `delta_t = r_t + gamma V_{t+1} - V_t` (V after the end = 0), `A_t = delta_t + gamma lambda
/// A_{t+1}`. Returns the advantages and the returns `A_t + V_t`.
pub fn gae(rewards: &[f64], values: &[f64], gamma: f64, lambda: f64) -> (Vec<f64>, Vec<f64>) {
    let n = rewards.len();
    let mut adv = vec![0.0; n];
    let mut next_adv = 0.0;
    for i in (0..n).rev() {
        let next_v = if i + 1 < n { values[i + 1] } else { 0.0 };
        let delta = rewards[i] + gamma * next_v - values[i];
        next_adv = delta + gamma * lambda * next_adv;
        adv[i] = next_adv;
    }
    let ret = adv.iter().zip(values).map(|(a, v)| a + v).collect();
    (adv, ret)
}
