//! PPO fine-tuning on the local engine, after imitation (BiG-CAM / CapAM papers): seeded
//! rollouts in which every robot runs the current network, the episode's completion rate as the
//! reward, GAE over each robot's decisions with a separate critic, and the clipped objective with
//! an entropy bonus.
//!
//! - Rollouts: episode `e` of iteration `i` is the scenario of seed
//!   [`ROLLOUT_SEED`]` + i * E + e` (the run's preset and size); robot `k` draws from
//!   `StableRng(mix(ppo seed, scenario seed), Robot(k))`, so the same state gives the same
//!   rollouts.
//! - Direct policies draw the entry from the masked softmax of `scores` (allowed: the depot and
//!   the feasible tasks fed, as `onnx_policy` does). Incentive policies explore with probability
//!   epsilon per decision: a LogNormal draw per fed feasible edge (mean `weight_mean`, std
//!   `weight_std`, the parameterisation of `onnx_policy::lognormal`), else the mean; then the
//!   core's matching decides. Only explored decisions enter the policy loss; their log-prob is
//!   the sum of the LogNormal log-densities over the fed feasible edges.
//! - Critic: an MLP (19 -> 64 -> 64 -> 1, tanh) over a fixed-size summary of the decision's
//!   inputs (see [`summary`]); its own parameters and Adam. Its values are computed after the
//!   rollouts (it does not change during them), in batches.
//! - Reward: the episode's completion rate (0..1) at its end, credited to each robot's last
//!   recorded decision; GAE per robot trajectory (terminal after the last decision);
//!   advantages normalised over the decisions of the policy loss.
//! - Update: `epochs` passes of shuffled minibatches (seeded), clipped ratio (clip 0.2), entropy
//!   bonus (direct: masked softmax entropy; incentive: mean LogNormal entropy per fed feasible
//!   edge), Adam with gradient-norm clipping; the critic regresses the GAE returns.

use std::collections::HashMap;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use candle_core::{DType, Device, Tensor, Var};
use mrta_common::decision::{expert_edge, Expert, Policy, View, Workspace};
use mrta_common::env::Env;
use mrta_common::local;
use mrta_common::rng::{StableRng, Stream};
use mrta_common::robot::RobotBrain;
use mrta_policy::contract::{Contract, Input, Kind, ROBOT_FEATURES, TASK_FEATURES};
use mrta_policy::features::{Features, DROPPED};
use mrta_policy::onnx_policy::lognormal;
use serde::{Deserialize, Serialize};

use crate::adam::Adam;
use crate::backend::Net;
use crate::data::{batch, fixed_contract, Sample};
use crate::imitate::{Checkpoint, TrainConfig};
use crate::plot::write_atomic;

/// First seed of the rollout scenarios (training 0.., validation 500000.., held-out 1000000..).
pub const ROLLOUT_SEED: u64 = 2_000_000;

/// The PPO hyperparameters (kept in the checkpoint).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PpoConfig {
    /// Episodes per iteration.
    pub episodes: usize,
    /// Incentive: probability per decision of the LogNormal draw (else the mean).
    pub epsilon: f64,
    /// Clip of the probability ratio.
    pub clip: f64,
    pub gamma: f64,
    pub lambda: f64,
    /// Weight of the entropy bonus.
    pub entropy: f64,
    /// Passes over an iteration's decisions.
    pub epochs: usize,
    pub minibatch: usize,
    pub lr: f64,
    pub critic_lr: f64,
    /// Seed of the rollout draws and the minibatch order.
    pub seed: u64,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            episodes: 8,
            epsilon: 0.2,
            clip: 0.2,
            gamma: 1.0,
            lambda: 0.95,
            entropy: 0.01,
            epochs: 4,
            minibatch: 32,
            lr: 1e-4,
            critic_lr: 1e-3,
            seed: 0,
        }
    }
}

/// splitmix64 of three words.
fn mix(a: u64, b: u64, c: u64) -> u64 {
    let mut z = a ^ b.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ c.wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// One recorded decision of a rollout.
#[derive(Clone, Debug)]
pub struct Step {
    pub robot: u32,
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
}

/// The inputs of a decision, in [`Input::ALL`] order (batch 1, flattened), as `data::Recorder`.
fn inputs_of(f: &Features, view: &View<'_>, ws: &Workspace) -> Vec<Vec<f32>> {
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
/// and std of the LogNormal itself), and the mean LogNormal entropy per masked edge: [B] each.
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
    let ent = ((mu + (s2.log()? * 0.5)?)? + (0.5 + half_ln_2pi))?;
    let n = mask.sum((1, 2))?.maximum(1.0)?;
    let ent = (ent * mask)?.sum((1, 2))?.broadcast_div(&n)?;
    Ok((logp, ent))
}

/// The rollout policy of one robot: decides with the network, records each decision.
struct Actor {
    contract: Contract,
    features: Features,
    net: Arc<Mutex<Net>>,
    sink: Arc<Mutex<Vec<Step>>>,
    rng: StableRng,
    robot: u32,
    epsilon: f64,
    weights: Vec<f64>,
    row_map: Vec<usize>,
    col_map: Vec<usize>,
    fallbacks: u64,
}

fn one(inputs: &[Vec<f32>], t: usize, r: usize) -> anyhow::Result<HashMap<&'static str, Tensor>> {
    let s = Sample {
        inputs: inputs.to_vec(),
        edges: vec![0.0; r * t],
        edge_mask: vec![0.0; r * t],
        choice: 0,
    };
    Ok(batch(&[&s], t, r)?.inputs)
}

fn output(out: &HashMap<String, Tensor>, name: &str) -> anyhow::Result<Tensor> {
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
        let top = (0..=cols.len())
            .filter(|&e| allowed(e))
            .map(|e| f64::from(scores[e]))
            .fold(f64::NEG_INFINITY, f64::max);
        anyhow::ensure!(top.is_finite(), "scores of the allowed entries not finite");
        let total: f64 = (0..=cols.len())
            .filter(|&e| allowed(e))
            .map(|e| (f64::from(scores[e]) - top).exp())
            .sum();
        let mut u = self.rng.unit() * total;
        let mut best = 0;
        for e in (0..=cols.len()).filter(|&e| allowed(e)) {
            let p = (f64::from(scores[e]) - top).exp();
            best = e;
            if u < p {
                break;
            }
            u -= p;
        }
        let (t, r) = (self.features.t, self.features.r);
        self.record(Step {
            robot: self.robot,
            sample: Sample {
                inputs,
                edges: vec![0.0; r * t],
                edge_mask: vec![0.0; r * t],
                choice: best as u32,
            },
            explored: true,
            old_logp: scores[best],
        });
        Ok((best > 0).then(|| ws.open[cols[best - 1]]))
    }

    fn incentive(&mut self, view: &View<'_>, ws: &mut Workspace) -> anyhow::Result<Option<u32>> {
        let inputs = inputs_of(&self.features, view, ws);
        let out = self.forward(&inputs)?;
        let mean_t = output(&out, "weight_mean")?;
        let std_t = output(&out, "weight_std")?;
        let mean = mean_t.flatten_all()?.to_vec1::<f32>()?;
        let std = std_t.flatten_all()?.to_vec1::<f32>()?;
        let explore = self.rng.unit() < self.epsilon;
        let (t, r) = (self.features.t, self.features.r);
        self.weights.clear();
        self.weights.resize(r * t, f64::NAN);
        let mut edges = vec![0.0f32; r * t];
        let mut mask = vec![0.0f32; r * t];
        for (a, &ri) in self.features.robot_rows.iter().enumerate() {
            let row = &ws.rows[ri];
            for (b, &c) in self.features.task_cols.iter().enumerate() {
                if expert_edge(view.env, row, ws.open[c]).is_none() {
                    continue;
                }
                let k = a * t + b;
                let m = f64::from(mean[k]);
                anyhow::ensure!(m.is_finite() && m > 0.0, "weight_mean {m}");
                let w = if explore {
                    let s = f64::from(std[k]);
                    anyhow::ensure!(s.is_finite() && s >= 0.0, "weight_std {s}");
                    lognormal(&mut self.rng, m, s)
                } else {
                    m
                };
                anyhow::ensure!(w.is_finite() && w > 0.0, "weight {w}");
                self.weights[k] = w;
                edges[k] = w as f32;
                mask[k] = 1.0;
            }
        }
        let old_logp = if explore {
            let dev = &Device::Cpu;
            let w = Tensor::from_slice(&edges, (1, r, t), dev)?;
            let m = Tensor::from_slice(&mask, (1, r, t), dev)?;
            let (lp, _) = lognormal_terms(&mean_t.detach(), &std_t.detach(), &w, &m)?;
            lp.to_vec1::<f32>()?[0]
        } else {
            0.0
        };
        self.record(Step {
            robot: self.robot,
            sample: Sample {
                inputs,
                edges,
                edge_mask: mask,
                choice: 0,
            },
            explored: explore,
            old_logp,
        });
        // The crop, as onnx_policy: rows and columns the model did not see get no edge.
        self.row_map.clear();
        self.row_map.extend(
            self.features
                .row_slot
                .iter()
                .copied()
                .filter(|&s| s != DROPPED),
        );
        self.col_map.clear();
        self.col_map.extend(
            self.features
                .col_slot
                .iter()
                .copied()
                .filter(|&s| s != DROPPED),
        );
        let row_slot = &self.features.row_slot;
        let mut idx = 0;
        ws.rows.retain(|_| {
            idx += 1;
            row_slot[idx - 1] != DROPPED
        });
        let col_slot = &self.features.col_slot;
        let mut idx = 0;
        ws.open.retain(|_| {
            idx += 1;
            col_slot[idx - 1] != DROPPED
        });
        let (weights, row_map, col_map) = (&self.weights, &self.row_map, &self.col_map);
        ws.build_graph(view.env, |_, r, c| weights[row_map[r] * t + col_map[c]]);
        Ok(ws.own_match())
    }
}

impl Policy for Actor {
    fn name(&self) -> &str {
        "ppo-rollout"
    }

    fn choose(&mut self, view: &View<'_>, ws: &mut Workspace) -> Option<u32> {
        if ws.feasible.is_empty() {
            return None;
        }
        ws.build_rows(view);
        if !ws.own_row {
            return None;
        }
        self.features.select(&self.contract, view, ws);
        let r = match self.contract.kind {
            Kind::Incentive => self.incentive(view, ws),
            Kind::Direct => self.direct(view, ws),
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

/// The rollouts of `iteration`: `ppo.episodes` episodes with every robot on `net`.
pub fn rollouts(
    net: &Net,
    config: &TrainConfig,
    ppo: &PpoConfig,
    iteration: u64,
) -> anyhow::Result<Vec<Rollout>> {
    let shared = Arc::new(Mutex::new(Net::with_weights(net.spec, &net.weights()?)?));
    let preset = config.preset()?;
    let (t, r) = (config.tasks, config.robots as usize);
    let mut out = Vec::with_capacity(ppo.episodes);
    for e in 0..ppo.episodes as u64 {
        let scenario_seed = ROLLOUT_SEED + iteration * ppo.episodes as u64 + e;
        let scenario = preset.generate(config.tasks, config.robots, scenario_seed);
        let env = Env::new(&scenario);
        let sink = Arc::new(Mutex::new(Vec::new()));
        let draw_seed = mix(ppo.seed, scenario_seed, 0x50_50_4F);
        let brains = (0..env.robots)
            .map(|k| {
                let p: Box<dyn Policy> = Box::new(Actor {
                    contract: fixed_contract(net.kind, t, r),
                    features: Features::with_capacity(r, t),
                    net: shared.clone(),
                    sink: sink.clone(),
                    rng: StableRng::new(draw_seed, Stream::Robot(k)),
                    robot: k,
                    epsilon: ppo.epsilon,
                    weights: Vec::new(),
                    row_map: Vec::new(),
                    col_map: Vec::new(),
                    fallbacks: 0,
                });
                RobotBrain::new(&env, k, p)
            })
            .collect();
        let episode = local::run(&env, brains, &mut local::Quiet);
        let done = episode.world.done_at.iter().filter(|d| d.is_some()).count();
        let completion = done as f64 / episode.world.done_at.len().max(1) as f64;
        let steps = match sink.lock() {
            Ok(mut v) => std::mem::take(&mut *v),
            Err(_) => anyhow::bail!("rollout sink lock poisoned"),
        };
        out.push(Rollout {
            scenario_seed,
            steps,
            completion,
        });
    }
    Ok(out)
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

/// Width of the critic's input.
pub const SUMMARY: usize = 19;
const WIDTH: usize = 64;

/// What the critic sees of a decision (fixed size whatever T and R): the mean features of the
/// real task rows (x, y, slack / alpha, outstanding / capacity: 4), the share of task rows that
/// are real (1) and of entries allowed by the action mask (1), the deciding robot's features
/// (5), the mean features of the real robot rows (5), the share of robot rows that are real (1)
/// and the depot (2).
pub fn summary(s: &Sample, t: usize, r: usize) -> [f32; SUMMARY] {
    let at = |i: Input| &s.inputs[Input::ALL.iter().position(|&x| x == i).unwrap_or(0)];
    let (tf, tm) = (at(Input::TaskFeatures), at(Input::TaskMask));
    let (rf, rm) = (at(Input::RobotFeatures), at(Input::RobotMask));
    let (depot, am) = (at(Input::Depot), at(Input::ActionMask));
    let mut out = [0.0f32; SUMMARY];
    let nt: f32 = tm.iter().sum();
    for j in 0..t {
        for f in 0..TASK_FEATURES {
            out[f] += tm[j] * tf[j * TASK_FEATURES + f] / nt.max(1.0);
        }
    }
    out[4] = nt / t.max(1) as f32;
    out[5] = am.iter().sum::<f32>() / (t + 1) as f32;
    out[6..6 + ROBOT_FEATURES].copy_from_slice(&rf[..ROBOT_FEATURES]);
    let nr: f32 = rm.iter().sum();
    for j in 0..r {
        for f in 0..ROBOT_FEATURES {
            out[11 + f] += rm[j] * rf[j * ROBOT_FEATURES + f] / nr.max(1.0);
        }
    }
    out[16] = nr / r.max(1) as f32;
    out[17] = depot[0];
    out[18] = depot[1];
    out
}

/// The value head: an MLP over [`summary`].
#[derive(Debug)]
pub struct Critic {
    pub params: Vec<Var>,
}

impl Critic {
    /// Uniform(-1/sqrt(fan_in), 1/sqrt(fan_in)) weights from `seed`, zero biases.
    pub fn new(seed: u64) -> anyhow::Result<Critic> {
        let dev = &Device::Cpu;
        let mut params = Vec::new();
        let mut j = 0u64;
        for (fan_in, fan_out) in [(SUMMARY, WIDTH), (WIDTH, WIDTH), (WIDTH, 1)] {
            let bound = 1.0 / (fan_in as f64).sqrt();
            let w: Vec<f32> = (0..fan_in * fan_out)
                .map(|_| {
                    j += 1;
                    let u = (mix(seed, 0x00C8_171C, j) >> 11) as f64 / (1u64 << 53) as f64;
                    ((2.0 * u - 1.0) * bound) as f32
                })
                .collect();
            params.push(Var::from_vec(w, (fan_in, fan_out), dev)?);
            params.push(Var::zeros((1, fan_out), DType::F32, dev)?);
        }
        Ok(Critic { params })
    }

    pub fn with_weights(weights: &[Vec<f32>]) -> anyhow::Result<Critic> {
        let c = Critic::new(0)?;
        anyhow::ensure!(
            weights.len() == c.params.len(),
            "critic weights: {} tensors",
            weights.len()
        );
        for (p, w) in c.params.iter().zip(weights) {
            anyhow::ensure!(p.elem_count() == w.len(), "critic weights: bad tensor size");
            p.set(&Tensor::from_slice(w, p.dims(), &Device::Cpu)?)?;
        }
        Ok(c)
    }

    pub fn weights(&self) -> anyhow::Result<Vec<Vec<f32>>> {
        self.params
            .iter()
            .map(|p| Ok(p.as_tensor().flatten_all()?.to_vec1::<f32>()?))
            .collect()
    }

    /// Values of summaries `x` [B, SUMMARY]: [B].
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let p = |i: usize| self.params[i].as_tensor();
        let h = x.matmul(p(0))?.broadcast_add(p(1))?.tanh()?;
        let h = h.matmul(p(2))?.broadcast_add(p(3))?.tanh()?;
        h.matmul(p(4))?.broadcast_add(p(5))?.squeeze(1)
    }
}

/// One point of the PPO curve (one iteration).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PpoPoint {
    pub iteration: u64,
    /// Mean completion rate (percent) of the iteration's rollouts (before its update).
    pub completion: f64,
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    /// Share of the policy-loss ratios outside [1 - clip, 1 + clip], over every minibatch.
    pub clip_fraction: f64,
    /// Decisions recorded / in the policy loss.
    pub decisions: usize,
    pub policy_decisions: usize,
    pub seconds: f64,
}

/// A resumable state of a PPO run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PpoCheckpoint {
    pub format: String,
    pub config: TrainConfig,
    pub ppo: PpoConfig,
    /// The imitation checkpoint the run started from.
    pub init: String,
    pub iteration: u64,
    pub weights: Vec<Vec<f32>>,
    pub adam: Adam,
    pub critic: Vec<Vec<f32>>,
    pub critic_adam: Adam,
    pub curve: Vec<PpoPoint>,
}

pub const PPO_CHECKPOINT_FORMAT: &str = "mrta-train-ppo-checkpoint-1";

impl PpoCheckpoint {
    pub fn load(path: &Path) -> anyhow::Result<PpoCheckpoint> {
        let bytes = std::fs::read(path)
            .map_err(|e| anyhow::anyhow!("checkpoint {}: {e}", path.display()))?;
        let c: PpoCheckpoint = postcard::from_bytes(&bytes)
            .ok()
            .filter(|c: &PpoCheckpoint| c.format == PPO_CHECKPOINT_FORMAT)
            .ok_or_else(|| {
                anyhow::anyhow!(
                    "checkpoint {}: not a {PPO_CHECKPOINT_FORMAT} file",
                    path.display()
                )
            })?;
        Ok(c)
    }

    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        let bytes = postcard::to_stdvec(self)?;
        write_atomic(path, &bytes)
            .map_err(|e| anyhow::anyhow!("checkpoint {}: {e}", path.display()))
    }
}

/// A PPO run in progress.
pub struct Ppo {
    pub config: TrainConfig,
    pub ppo: PpoConfig,
    pub init: String,
    pub net: Net,
    pub adam: Adam,
    pub critic: Critic,
    pub critic_adam: Adam,
    pub iteration: u64,
    pub curve: Vec<PpoPoint>,
    /// The rollouts of the last iteration (tests look at them).
    pub last: Vec<Rollout>,
    started: Instant,
    seconds_before: f64,
}

impl std::fmt::Debug for Ppo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ppo")
            .field("config", &self.config)
            .field("ppo", &self.ppo)
            .field("iteration", &self.iteration)
            .finish_non_exhaustive()
    }
}

/// A decision of the update: the rollout step with its advantage and return.
struct Item<'a> {
    step: &'a Step,
    adv: f32,
    ret: f32,
}

impl Ppo {
    /// A new run from an imitation checkpoint (its configuration and weights).
    pub fn from_imitation(c: Checkpoint, ppo: PpoConfig, init: String) -> anyhow::Result<Ppo> {
        let net = Net::with_weights(c.config.spec()?, &c.weights)?;
        let adam = Adam::new(ppo.lr, &net.params);
        let critic = Critic::new(mix(c.config.seed, ppo.seed, 0xC417))?;
        let critic_adam = Adam::new(ppo.critic_lr, &critic.params);
        Ppo::with_state(
            c.config,
            ppo,
            init,
            net,
            adam,
            critic,
            critic_adam,
            0,
            Vec::new(),
        )
    }

    /// A run continued from its checkpoint: the same run.
    pub fn resume(c: PpoCheckpoint) -> anyhow::Result<Ppo> {
        let net = Net::with_weights(c.config.spec()?, &c.weights)?;
        let critic = Critic::with_weights(&c.critic)?;
        anyhow::ensure!(
            c.adam.m.len() == net.params.len() && c.critic_adam.m.len() == critic.params.len(),
            "checkpoint optimiser state does not fit the networks"
        );
        Ppo::with_state(
            c.config,
            c.ppo,
            c.init,
            net,
            c.adam,
            critic,
            c.critic_adam,
            c.iteration,
            c.curve,
        )
    }

    #[allow(clippy::too_many_arguments)]
    fn with_state(
        config: TrainConfig,
        ppo: PpoConfig,
        init: String,
        net: Net,
        adam: Adam,
        critic: Critic,
        critic_adam: Adam,
        iteration: u64,
        curve: Vec<PpoPoint>,
    ) -> anyhow::Result<Ppo> {
        anyhow::ensure!(ppo.episodes > 0, "episodes must be >= 1");
        anyhow::ensure!(ppo.minibatch > 0, "the minibatch must be >= 1");
        let seconds_before = curve.last().map_or(0.0, |p| p.seconds);
        Ok(Ppo {
            config,
            ppo,
            init,
            net,
            adam,
            critic,
            critic_adam,
            iteration,
            curve,
            last: Vec::new(),
            started: Instant::now(),
            seconds_before,
        })
    }

    pub fn seconds(&self) -> f64 {
        self.seconds_before + self.started.elapsed().as_secs_f64()
    }

    fn values(&self, steps: &[&Step]) -> anyhow::Result<Vec<f64>> {
        let (t, r) = (self.config.tasks, self.config.robots as usize);
        let mut out = Vec::with_capacity(steps.len());
        for chunk in steps.chunks(256) {
            let x = summaries(chunk, t, r)?;
            let v = self.critic.forward(&x)?.to_vec1::<f32>()?;
            out.extend(v.into_iter().map(f64::from));
        }
        Ok(out)
    }

    /// One iteration: rollouts, GAE, the update; returns its curve point.
    pub fn iterate(&mut self) -> anyhow::Result<PpoPoint> {
        let rollouts = rollouts(&self.net, &self.config, &self.ppo, self.iteration)?;
        let completion = 100.0 * rollouts.iter().map(|r| r.completion).sum::<f64>()
            / rollouts.len().max(1) as f64;
        // Per-robot trajectories and their advantages.
        let mut items: Vec<Item<'_>> = Vec::new();
        for ro in &rollouts {
            let robots = ro.steps.iter().map(|s| s.robot + 1).max().unwrap_or(0);
            for k in 0..robots {
                let traj: Vec<&Step> = ro.steps.iter().filter(|s| s.robot == k).collect();
                if traj.is_empty() {
                    continue;
                }
                let values = self.values(&traj)?;
                let mut rewards = vec![0.0; traj.len()];
                rewards[traj.len() - 1] = ro.completion;
                let (adv, ret) = gae(&rewards, &values, self.ppo.gamma, self.ppo.lambda);
                for (i, step) in traj.into_iter().enumerate() {
                    items.push(Item {
                        step,
                        adv: adv[i] as f32,
                        ret: ret[i] as f32,
                    });
                }
            }
        }
        let (policy_loss, entropy, clip_fraction, policy_decisions) = self.update_policy(&items)?;
        let value_loss = self.update_critic(&items)?;
        let decisions = items.len();
        drop(items);
        self.iteration += 1;
        self.last = rollouts;
        let p = PpoPoint {
            iteration: self.iteration,
            completion,
            policy_loss,
            value_loss,
            entropy,
            clip_fraction,
            decisions,
            policy_decisions,
            seconds: self.seconds(),
        };
        self.curve.push(p.clone());
        Ok(p)
    }

    /// Seeded shuffle of 0..n for pass `pass` of this iteration.
    fn order(&self, n: usize, pass: u64) -> Vec<usize> {
        let mut v: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            let j = (mix(self.ppo.seed, self.iteration, pass * 1_000_003 + i as u64)
                % (i as u64 + 1)) as usize;
            v.swap(i, j);
        }
        v
    }

    /// The clipped-objective epochs; returns the mean policy loss, mean entropy, clip
    /// fraction and the number of decisions used.
    fn update_policy(&mut self, items: &[Item<'_>]) -> anyhow::Result<(f64, f64, f64, usize)> {
        let used: Vec<&Item<'_>> = items.iter().filter(|i| i.step.explored).collect();
        if used.is_empty() {
            return Ok((f64::NAN, f64::NAN, f64::NAN, 0));
        }
        let n = used.len() as f64;
        let mean = used.iter().map(|i| f64::from(i.adv)).sum::<f64>() / n;
        let var = used
            .iter()
            .map(|i| (f64::from(i.adv) - mean).powi(2))
            .sum::<f64>()
            / n;
        let sd = var.sqrt() + 1e-8;
        let (t, r) = (self.config.tasks, self.config.robots as usize);
        let dev = &Device::Cpu;
        let (mut loss_sum, mut ent_sum, mut count) = (0.0, 0.0, 0usize);
        let (mut clipped, mut ratios) = (0usize, 0usize);
        for epoch in 0..self.ppo.epochs as u64 {
            let order = self.order(used.len(), epoch);
            for chunk in order.chunks(self.ppo.minibatch) {
                let picked: Vec<&Item<'_>> = chunk.iter().map(|&i| used[i]).collect();
                let samples: Vec<&Sample> = picked.iter().map(|i| &i.step.sample).collect();
                let b = batch(&samples, t, r)?;
                let out = self.net.forward(&b.inputs)?;
                let (logp, ent) = match self.net.kind {
                    Kind::Direct => {
                        let scores = output(&out, "scores")?;
                        let logp = scores.gather(&b.choice, 1)?.squeeze(1)?;
                        let am = b
                            .inputs
                            .get("action_mask")
                            .ok_or_else(|| anyhow::anyhow!("no action_mask"))?;
                        let ent = (scores.exp()? * &scores)?.mul(am)?.sum(1)?.neg()?;
                        (logp, ent)
                    }
                    Kind::Incentive => lognormal_terms(
                        &output(&out, "weight_mean")?,
                        &output(&out, "weight_std")?,
                        &b.edges,
                        &b.edge_mask,
                    )?,
                };
                let old: Vec<f32> = picked.iter().map(|i| i.step.old_logp).collect();
                let adv: Vec<f32> = picked
                    .iter()
                    .map(|i| ((f64::from(i.adv) - mean) / sd) as f32)
                    .collect();
                let old = Tensor::from_vec(old, picked.len(), dev)?;
                let adv = Tensor::from_vec(adv, picked.len(), dev)?;
                let ratio = (logp - old)?.clamp(-20.0f32, 20.0f32)?.exp()?;
                let c = self.ppo.clip as f32;
                for x in ratio.to_vec1::<f32>()? {
                    clipped += usize::from((x - 1.0).abs() > c);
                    ratios += 1;
                }
                let s1 = (&ratio * &adv)?;
                let s2 = (ratio.clamp(1.0 - c, 1.0 + c)? * &adv)?;
                let pl = s1.minimum(&s2)?.mean_all()?.neg()?;
                let em = ent.mean_all()?;
                let loss = (&pl - (&em * self.ppo.entropy)?)?;
                let grads = loss.backward()?;
                self.adam.step(&self.net.params, &grads)?;
                loss_sum += f64::from(pl.to_scalar::<f32>()?);
                ent_sum += f64::from(em.to_scalar::<f32>()?);
                count += 1;
            }
        }
        let c = count.max(1) as f64;
        let cf = clipped as f64 / ratios.max(1) as f64;
        Ok((loss_sum / c, ent_sum / c, cf, used.len()))
    }

    /// The critic's regression onto the returns; returns its mean loss.
    fn update_critic(&mut self, items: &[Item<'_>]) -> anyhow::Result<f64> {
        let (t, r) = (self.config.tasks, self.config.robots as usize);
        let (mut sum, mut count) = (0.0, 0usize);
        for epoch in 0..self.ppo.epochs as u64 {
            let order = self.order(items.len(), 1_000 + epoch);
            for chunk in order.chunks(self.ppo.minibatch) {
                let steps: Vec<&Step> = chunk.iter().map(|&i| items[i].step).collect();
                let x = summaries(&steps, t, r)?;
                let ret: Vec<f32> = chunk.iter().map(|&i| items[i].ret).collect();
                let ret = Tensor::from_vec(ret, chunk.len(), &Device::Cpu)?;
                let l = (self.critic.forward(&x)? - ret)?.sqr()?.mean_all()?;
                let grads = l.backward()?;
                self.critic_adam.step(&self.critic.params, &grads)?;
                sum += f64::from(l.to_scalar::<f32>()?);
                count += 1;
            }
        }
        Ok(sum / count.max(1) as f64)
    }

    pub fn checkpoint(&self) -> anyhow::Result<PpoCheckpoint> {
        Ok(PpoCheckpoint {
            format: PPO_CHECKPOINT_FORMAT.to_string(),
            config: self.config.clone(),
            ppo: self.ppo.clone(),
            init: self.init.clone(),
            iteration: self.iteration,
            weights: self.net.weights()?,
            adam: self.adam.clone(),
            critic: self.critic.weights()?,
            critic_adam: self.critic_adam.clone(),
            curve: self.curve.clone(),
        })
    }
}

/// The critic inputs of `steps`: [B, SUMMARY].
fn summaries(steps: &[&Step], t: usize, r: usize) -> candle_core::Result<Tensor> {
    let data: Vec<f32> = steps
        .iter()
        .flat_map(|s| summary(&s.sample, t, r))
        .collect();
    Tensor::from_vec(data, (steps.len(), SUMMARY), &Device::Cpu)
}

/// The PPO curve as CSV.
pub fn curve_csv(curve: &[PpoPoint]) -> String {
    let mut s = String::from(
        "iteration,rollout_completion,policy_loss,value_loss,entropy,clip_fraction,decisions,\
         policy_decisions,seconds\n",
    );
    for p in curve {
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{:.3}\n",
            p.iteration,
            p.completion,
            p.policy_loss,
            p.value_loss,
            p.entropy,
            p.clip_fraction,
            p.decisions,
            p.policy_decisions,
            p.seconds
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use mrta_policy::arch::Hyper;

    fn init(arch: &str) -> Checkpoint {
        let config = TrainConfig {
            arch: arch.into(),
            hyper: Hyper {
                hidden: 16,
                heads: 4,
                layers: 1,
                ..Hyper::PAPER
            },
            preset: "bigcam".into(),
            tasks: 20,
            robots: 3,
            scenarios: 1,
            validation: 0,
            batch: 16,
            lr: 1e-3,
            seed: 3,
        };
        let net = Net::new(config.spec().expect("spec")).expect("net");
        Checkpoint {
            format: crate::imitate::CHECKPOINT_FORMAT.into(),
            step: 0,
            weights: net.weights().expect("w"),
            adam: Adam::new(1e-3, &net.params),
            curve: Vec::new(),
            config,
        }
    }

    fn ppo() -> PpoConfig {
        PpoConfig {
            episodes: 2,
            epochs: 2,
            minibatch: 16,
            lr: 1e-3,
            // Every incentive decision explores, so the short test has policy-loss decisions.
            epsilon: 1.0,
            seed: 11,
            ..PpoConfig::default()
        }
    }

    fn run(arch: &str, iterations: usize) -> Ppo {
        let mut p = Ppo::from_imitation(init(arch), ppo(), "test".into()).expect("ppo");
        for _ in 0..iterations {
            p.iterate().expect("iterate");
        }
        p
    }

    #[test]
    fn the_same_seed_gives_the_same_rollouts_and_weights() {
        for arch in ["bigcam", "capam"] {
            let (a, b) = (run(arch, 2), run(arch, 2));
            assert!(!a.last.is_empty() && !a.last[0].steps.is_empty());
            assert_eq!(
                format!("{:?}", a.last),
                format!("{:?}", b.last),
                "{arch} rollouts"
            );
            assert_eq!(a.net.weights().expect("w"), b.net.weights().expect("w"));
            assert_eq!(
                a.critic.weights().expect("w"),
                b.critic.weights().expect("w")
            );
            assert_eq!(a.curve.len(), 2);
        }
    }

    #[test]
    fn resume_continues_the_same_run() {
        let straight = run("capam", 2);
        let first = run("capam", 1);
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("ppo.ckpt");
        first.checkpoint().expect("ckpt").save(&path).expect("save");
        let mut resumed = Ppo::resume(PpoCheckpoint::load(&path).expect("load")).expect("resume");
        resumed.iterate().expect("iterate");
        assert_eq!(resumed.iteration, 2);
        assert_eq!(
            straight.net.weights().expect("w"),
            resumed.net.weights().expect("w")
        );
        assert_eq!(straight.adam.m, resumed.adam.m);
        assert_eq!(
            straight.critic.weights().expect("w"),
            resumed.critic.weights().expect("w")
        );
    }

    #[test]
    fn gae_matches_the_hand_computation() {
        // Three decisions, reward 0.5 at the end, gamma 1, lambda 0.5.
        let (adv, ret) = gae(&[0.0, 0.0, 0.5], &[0.2, 0.3, 0.4], 1.0, 0.5);
        // delta = [0.3 - 0.2, 0.4 - 0.3, 0.5 - 0.4] = [0.1, 0.1, 0.1]
        // A2 = 0.1; A1 = 0.1 + 0.5 * 0.1 = 0.15; A0 = 0.1 + 0.5 * 0.15 = 0.175
        let want = [0.175, 0.15, 0.1];
        for (a, w) in adv.iter().zip(want) {
            assert!((a - w).abs() < 1e-12, "{adv:?}");
        }
        for (r, w) in ret.iter().zip([0.375, 0.45, 0.5]) {
            assert!((r - w).abs() < 1e-12, "{ret:?}");
        }
        // gamma 0.99, lambda 0.95, two steps: delta1 = 1 - 0.5, delta0 = 0.99 * 0.5 - 0.25.
        let (adv, _) = gae(&[0.0, 1.0], &[0.25, 0.5], 0.99, 0.95);
        let a1 = 0.5;
        let a0 = (0.99 * 0.5 - 0.25) + 0.99 * 0.95 * a1;
        assert!(
            (adv[1] - a1).abs() < 1e-12 && (adv[0] - a0).abs() < 1e-12,
            "{adv:?}"
        );
    }

    #[test]
    fn an_update_changes_the_weights_and_the_export_runs_an_episode() {
        for arch in ["bigcam", "capam"] {
            let before = init(arch).weights;
            let p = run(arch, 1);
            assert!(p.curve[0].policy_decisions > 0, "{arch}: {:?}", p.curve[0]);
            assert_ne!(
                before,
                p.net.weights().expect("w"),
                "{arch}: weights unchanged"
            );
            let dir = tempfile::tempdir().expect("dir");
            let path = dir.path().join(format!("{arch}.onnx"));
            mrta_policy::writer::write(&p.net.export().expect("export"), &path).expect("write");
            let held_out =
                crate::data::scenarios(mrta_common::preset::Preset::Bigcam, 20, 3, 77, 1);
            let stats = crate::eval::evaluate(&path.to_string_lossy(), &held_out, 0)
                .expect("the exported file is accepted as a policy");
            assert_eq!(stats.scenarios, 1);
            assert!(stats.mean.is_finite());
        }
    }

    #[test]
    fn mrta_train_method_ppo_writes_a_policy_with_its_model_card_and_resumes() {
        use crate::cli::{Method, TrainArgs};
        let dir = tempfile::tempdir().expect("dir");
        let init_path = dir.path().join("init.ckpt");
        init("capam").save(&init_path).expect("save");
        let out = dir.path().join("ppo.onnx");
        let mut args = TrainArgs {
            method: Method::Ppo,
            kind: None,
            arch: None,
            preset: "bigcam".into(),
            tasks: 20,
            robots: 3,
            steps: 0,
            out: out.clone(),
            resume: None,
            scenarios: 1,
            validation: 0,
            eval: 1,
            batch: 16,
            lr: None,
            seed: 5,
            hidden: 16,
            layers: 1,
            log_every: 1,
            checkpoint_every: 1,
            keep_checkpoints: false,
            init: Some(init_path),
            iterations: 1,
            episodes: 1,
            epsilon: 0.2,
            epochs: 1,
            entropy: 0.01,
        };
        let report = crate::cli::run(&args, "mrta train --method ppo").expect("ppo run");
        assert_eq!(report.steps, 1);
        assert_eq!(report.evaluation.len(), 3);
        let bytes = std::fs::read(&out).expect("policy file");
        let model = mrta_policy::LoadedModel::from_bytes(&bytes, "ppo").expect("contract");
        let meta = |k: &str| {
            model
                .contract
                .metadata
                .iter()
                .find(|(key, _)| key == k)
                .map(|(_, v)| v.clone())
        };
        assert_eq!(meta("mrta.train.method").as_deref(), Some("ppo"));
        assert_eq!(meta("mrta.train.iterations").as_deref(), Some("1"));
        assert!(meta("mrta.train.held_out").is_some());
        let csv = std::fs::read_to_string(dir.path().join("ppo.curve.csv")).expect("curve");
        assert_eq!(csv.lines().count(), 2, "{csv}");
        // --resume continues to --iterations 2 from the run's checkpoint.
        args.resume = Some(dir.path().join("ppo.ckpt"));
        args.iterations = 2;
        args.eval = 0;
        let report = crate::cli::run(&args, "mrta train --method ppo --resume").expect("resume");
        assert_eq!(report.steps, 2);
    }

    #[test]
    fn the_loss_log_prob_at_the_rollout_weights_is_the_rollouts() {
        for arch in ["bigcam", "capam"] {
            let mut p = Ppo::from_imitation(init(arch), ppo(), "test".into()).expect("ppo");
            let ro = rollouts(&p.net, &p.config, &p.ppo, 0).expect("rollouts");
            let steps: Vec<&Step> = ro
                .iter()
                .flat_map(|r| r.steps.iter())
                .filter(|s| s.explored)
                .collect();
            assert!(!steps.is_empty());
            let samples: Vec<&Sample> = steps.iter().map(|s| &s.sample).collect();
            let b = batch(&samples, 20, 3).expect("batch");
            let out = p.net.forward(&b.inputs).expect("forward");
            let logp = match p.net.kind {
                Kind::Direct => output(&out, "scores")
                    .expect("scores")
                    .gather(&b.choice, 1)
                    .expect("gather")
                    .squeeze(1)
                    .expect("squeeze"),
                Kind::Incentive => {
                    lognormal_terms(
                        &output(&out, "weight_mean").expect("m"),
                        &output(&out, "weight_std").expect("s"),
                        &b.edges,
                        &b.edge_mask,
                    )
                    .expect("terms")
                    .0
                }
            };
            let logp = logp.to_vec1::<f32>().expect("v");
            for (s, l) in steps.iter().zip(&logp) {
                let tol = 1e-3 * (1.0 + s.old_logp.abs());
                assert!(
                    (s.old_logp - l).abs() < tol,
                    "{arch}: rollout log-prob {} vs batch {l}",
                    s.old_logp
                );
            }
        }
    }

    #[test]
    fn lognormal_terms_match_the_closed_form() {
        let dev = &Device::Cpu;
        let (m, s, w) = (0.5f64, 0.1f64, 0.6f64);
        let t = |v: f64| Tensor::from_vec(vec![v as f32], (1, 1, 1), dev).expect("t");
        let (lp, ent) = lognormal_terms(&t(m), &t(s), &t(w), &t(1.0)).expect("terms");
        let s2 = (1.0 + (s / m).powi(2)).ln();
        let mu = m.ln() - 0.5 * s2;
        let want = -w.ln()
            - 0.5 * (2.0 * std::f64::consts::PI * s2).ln()
            - (w.ln() - mu).powi(2) / (2.0 * s2);
        let got = f64::from(lp.to_vec1::<f32>().expect("v")[0]);
        assert!((got - want).abs() < 1e-4, "{got} vs {want}");
        let want_ent = mu + 0.5 + 0.5 * (2.0 * std::f64::consts::PI * s2).ln();
        let got_ent = f64::from(ent.to_vec1::<f32>().expect("v")[0]);
        assert!((got_ent - want_ent).abs() < 1e-4, "{got_ent} vs {want_ent}");
    }
}
