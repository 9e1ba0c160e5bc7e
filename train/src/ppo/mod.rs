//! PPO fine-tuning on the local engine, after imitation (BiG-CAM / CapAM papers): seeded
//! rollouts in which every robot runs the current network, the episode's completion rate as the
//! reward, GAE over each robot's decisions with a separate critic, and the clipped objective with
//! an entropy bonus.
//!
//! - Rollouts: episode `e` of iteration `i` is rollout `n = i * E + e` of the run, the scenario
//!   of seed [`ROLLOUT_SEED`]` + n`, in the run's preset and size, or with `cells`, in
//!   `cells[n % len]` (training across sizes and presets); a run continued with new settings
//!   (`Ppo::continued`, a new stage) numbers its rollouts on after the earlier stages' (so
//!   `n` counts every rollout of the run); robot `k` draws from
//!   `StableRng(mix(ppo seed, scenario seed), Robot(k))`, so the same state gives the same
//!   rollouts.
//! - Direct policies draw the entry from the masked softmax of `scores` and record its
//!   log-probability, both by `onnx_policy::MaskedSoftmax`, the deployed policy's (allowed: the
//!   depot and the feasible tasks fed). Incentive policies explore with probability
//!   epsilon per decision: a LogNormal draw per fed feasible edge (mean `weight_mean`, std
//!   `weight_std`, the parameterisation of `onnx_policy::lognormal`), else the mean; then the
//!   core's matching decides (with `own_row`, only the deciding robot's row is drawn, the
//!   others take the mean). Only explored decisions enter the policy loss; their log-prob is
//!   the sum of the LogNormal log-densities over the drawn edges.
//! - Residual policies (ours, not the papers') explore the same way, with a normal draw per fed
//!   feasible edge of the log-factor (mean `log_factor`, std `log_factor_std`) instead of the
//!   LogNormal weight; the drawn factors scale the expert's incentive on the fed edges, the
//!   expert's own incentive stands on the rest of the bigraph, and one matching over the whole
//!   decides (`Features::match_residual`, the deployed policy's). Log-prob: the sum of the
//!   normal log-densities; entropy: the mean normal entropy.
//! - Critic: an MLP (19 -> 64 -> 64 -> 1, tanh) over a fixed-size summary of the decision's
//!   inputs (see [`summary`]); its own parameters and Adam. Its values are computed after the
//!   rollouts (it does not change during them), in batches.
//! - Reward: the episode's completion rate (0..1) less the expert's on the same scenario (a
//!   per-scenario baseline), at its end, credited to each robot's last recorded decision; with
//!   `credit` (ours), that share of the reward is instead each decision's own trip's part of
//!   the completion rate ([`rewards_of`], `rollout::delivery_credit`), which ties a decision's
//!   return to what it did rather than to hundreds of other decisions in a large world; GAE per
//!   robot trajectory (terminal after the last decision); with `hard` (ours), each episode's
//!   rewards are scaled by [`hard_weights`] (the scenarios the expert finds hard weigh more);
//!   advantages normalised over the decisions of the policy loss.
//! - Update: `epochs` passes of shuffled minibatches (seeded), clipped ratio (clip 0.2), entropy
//!   bonus (direct: masked softmax entropy; incentive: mean LogNormal entropy per fed feasible
//!   edge), Adam with gradient-norm clipping; the critic regresses the GAE returns.
//! - [`drive`]: `mrta train --method ppo`.

use std::path::Path;
use std::time::Instant;

use candle_core::{Device, Tensor};
use mrta_common::files::write_atomic;
use mrta_common::preset::Preset;
use mrta_common::scenario::{MAX_ROBOTS, MAX_TASKS};
use mrta_policy::contract::Kind;
use serde::{Deserialize, Serialize};

use crate::adam::Adam;
use crate::backend::Net;
use crate::data::{batch, Sample};
use crate::imitate::{Checkpoint, TrainConfig};

/// First seed of the rollout scenarios (training 0.., validation 500000.., held-out 1000000..).
pub const ROLLOUT_SEED: u64 = 2_000_000;

/// The PPO hyperparameters (kept in the checkpoint).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PpoConfig {
    /// Episodes per iteration.
    pub episodes: usize,
    /// Incentive: probability per decision of the LogNormal draw (else the mean).
    pub epsilon: f64,
    /// Incentive: draw only the deciding robot's row (its peers' rows take the mean), so that
    /// the log-prob sums over tens of edges instead of hundreds.
    pub own_row: bool,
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
    /// The worlds of the rollouts, in turn: rollout n (counted over the run) is of
    /// `cells[n % len]`; empty: the run's preset and size. The policy's crop stays the run's
    /// size.
    pub cells: Vec<RolloutCell>,
    /// The share of the reward credited per delivery (0..1, ours, not the papers'): each
    /// decision earns this share of its own trip's part of the completion rate (see
    /// [`rewards_of`]); the rest is the episode's completion less the expert's, at each
    /// robot's last decision. 0 (runs before it existed): the episode reward alone.
    #[serde(default)]
    pub credit: f64,
    /// The weight of the scenarios the expert finds hard (ours, not the papers'): each
    /// episode's rewards are scaled by `(m / E)^hard`, `E` the expert's completion on it and
    /// `m` the mean of `E` over the iteration's episodes of the same world ([`hard_weights`]),
    /// so that gains where the expert does poorly count more (aimed at a smaller spread
    /// between scenarios). 0 (runs before it existed): every episode alike.
    #[serde(default)]
    pub hard: f64,
}

/// A world of the rollouts (`--cells`): a preset (the run's when `None`) and a size.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RolloutCell {
    pub preset: Option<String>,
    pub tasks: usize,
    pub robots: u32,
}

impl std::fmt::Display for RolloutCell {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if let Some(p) = &self.preset {
            write!(f, "{p}:")?;
        }
        write!(f, "{}x{}", self.tasks, self.robots)
    }
}

impl std::str::FromStr for RolloutCell {
    type Err = String;

    /// `[PRESET:]TASKSxROBOTS`, e.g. `100x24` or `capamtd:100x13`.
    fn from_str(s: &str) -> Result<Self, String> {
        let (preset, size) = match s.split_once(':') {
            Some((p, rest)) => {
                if !Preset::ALL.iter().any(|k| k.name() == p) {
                    return Err(format!(
                        "{s:?}: unknown preset {p:?}; known: bigcam, capamtd"
                    ));
                }
                (Some(p.to_string()), rest)
            }
            None => (None, s),
        };
        let (t, r) = size
            .split_once('x')
            .ok_or_else(|| format!("{s:?}: expected [PRESET:]TASKSxROBOTS, e.g. 100x24"))?;
        let tasks: usize = t
            .parse()
            .map_err(|_| format!("{s:?}: {t:?} is not a number of tasks"))?;
        let robots: u32 = r
            .parse()
            .map_err(|_| format!("{s:?}: {r:?} is not a number of robots"))?;
        if !(1..=MAX_TASKS).contains(&tasks) || !(1..=MAX_ROBOTS).contains(&robots) {
            return Err(format!(
                "{s:?}: tasks must be 1 to {MAX_TASKS} and robots 1 to {MAX_ROBOTS}"
            ));
        }
        Ok(RolloutCell {
            preset,
            tasks,
            robots,
        })
    }
}

impl PpoConfig {
    /// The world of rollout `n` of the run: preset, tasks, robots.
    pub fn cell(&self, config: &TrainConfig, n: u64) -> anyhow::Result<(Preset, usize, u32)> {
        cell_of(&self.cells, config, n)
    }
}

/// The world of scenario `n` when scenarios are drawn from `cells` in turn (`cells[n % len]`; a
/// cell without a preset has `config`'s); without cells, `config`'s preset and size.
pub fn cell_of(
    cells: &[RolloutCell],
    config: &TrainConfig,
    n: u64,
) -> anyhow::Result<(Preset, usize, u32)> {
    if cells.is_empty() {
        return Ok((config.preset()?, config.tasks, config.robots));
    }
    let c = &cells[(n % cells.len() as u64) as usize];
    let preset = match &c.preset {
        None => config.preset()?,
        Some(name) => Preset::ALL
            .into_iter()
            .find(|p| p.name() == name)
            .ok_or_else(|| anyhow::anyhow!("unknown preset {name:?} in the cells"))?,
    };
    Ok((preset, c.tasks, c.robots))
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            episodes: 8,
            epsilon: 0.2,
            own_row: false,
            clip: 0.2,
            gamma: 1.0,
            lambda: 0.95,
            entropy: 0.01,
            epochs: 4,
            minibatch: 32,
            lr: 1e-4,
            critic_lr: 1e-3,
            seed: 0,
            cells: Vec::new(),
            credit: 0.0,
            hard: 0.0,
        }
    }
}

mod critic;
mod drive;
mod rollout;
#[cfg(test)]
mod tests;

pub use critic::{summary, Critic, SUMMARY};
pub use drive::drive;
pub use rollout::{gae, gaussian_terms, lognormal_terms, rollouts, Rollout, Step};
use rollout::{mix, output};

/// One point of the PPO curve (one iteration).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PpoPoint {
    pub iteration: u64,
    /// Mean completion rate (percent) of the iteration's rollouts (before its update).
    pub completion: f64,
    /// The expert's mean completion rate (percent) on the same scenarios: the reward is the
    /// difference.
    pub expert_completion: f64,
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

/// The progress line of an iteration's point (after `iteration I/N`).
impl std::fmt::Display for PpoPoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "rollout completion {:.2} % (expert {:.2} %) policy loss {:.4} value loss {:.4} \
             entropy {:.4} clipped {:.2} ({} decisions, {} in the policy loss)",
            self.completion,
            self.expert_completion,
            self.policy_loss,
            self.value_loss,
            self.entropy,
            self.clip_fraction,
            self.decisions,
            self.policy_decisions
        )
    }
}

/// A resumable state of a PPO run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PpoCheckpoint {
    pub format: String,
    pub config: TrainConfig,
    pub ppo: PpoConfig,
    /// The checkpoint the current stage started from: the imitation checkpoint, or for a run
    /// continued with new settings, the PPO checkpoint (then `stages` is not empty).
    pub init: String,
    pub iteration: u64,
    pub weights: Vec<Vec<f32>>,
    pub adam: Adam,
    pub critic: Vec<Vec<f32>>,
    pub critic_adam: Adam,
    pub curve: Vec<PpoPoint>,
    /// The earlier stages of a run continued with new PPO settings (`--init PPO.ckpt`), oldest
    /// first; empty for a run of one stage.
    pub stages: Vec<PpoStage>,
}

/// A finished stage of a PPO run: its settings, what it started from and where it ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PpoStage {
    pub ppo: PpoConfig,
    pub init: String,
    /// The run's iteration count when the stage ended (the next stage's first iteration is
    /// `until + 1`, counted from 1).
    pub until: u64,
}

/// Version 6: a run has `stages` (5: the PPO configuration has `cells`; 3: the hyperparameters
/// have `mlp_width`, see `imitate::CHECKPOINT_FORMAT`; 4 was a development build's).
pub const PPO_CHECKPOINT_FORMAT: &str = "mrta-train-ppo-checkpoint-6";
const PPO_CHECKPOINT_FORMAT_V5: &str = "mrta-train-ppo-checkpoint-5";

/// Version 5 of the checkpoint (no stages), read as a run of one stage.
#[derive(Deserialize)]
struct PpoCheckpointV5 {
    format: String,
    config: TrainConfig,
    ppo: PpoConfig,
    init: String,
    iteration: u64,
    weights: Vec<Vec<f32>>,
    adam: Adam,
    critic: Vec<Vec<f32>>,
    critic_adam: Adam,
    curve: Vec<PpoPoint>,
}

impl From<PpoCheckpointV5> for PpoCheckpoint {
    fn from(c: PpoCheckpointV5) -> Self {
        debug_assert_eq!(c.format, PPO_CHECKPOINT_FORMAT_V5);
        PpoCheckpoint {
            format: PPO_CHECKPOINT_FORMAT.to_string(),
            config: c.config,
            ppo: c.ppo,
            init: c.init,
            iteration: c.iteration,
            weights: c.weights,
            adam: c.adam,
            critic: c.critic,
            critic_adam: c.critic_adam,
            curve: c.curve,
            stages: Vec::new(),
        }
    }
}

impl PpoCheckpoint {
    pub fn load(path: &Path) -> anyhow::Result<PpoCheckpoint> {
        let bytes = mrta_common::files::read_bounded(
            path,
            mrta_common::files::POLICY_FILE_MAX,
            "checkpoint",
        )?;
        if crate::imitate::leading_format(&bytes).as_deref() == Some(PPO_CHECKPOINT_FORMAT_V5) {
            let c: PpoCheckpointV5 = postcard::from_bytes(&bytes).map_err(|e| {
                anyhow::anyhow!(
                    "checkpoint {}: not a {PPO_CHECKPOINT_FORMAT_V5} file ({e})",
                    path.display()
                )
            })?;
            return Ok(c.into());
        }
        crate::imitate::refuse_other_version(&bytes, path, PPO_CHECKPOINT_FORMAT)?;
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
        Ok(write_atomic(path, bytes)?)
    }

    /// Whether the file at `path` is a PPO checkpoint (of any version) rather than an
    /// imitation one: its leading format string says so.
    pub fn is_ppo(path: &Path) -> anyhow::Result<bool> {
        let bytes = mrta_common::files::read_bounded(
            path,
            mrta_common::files::POLICY_FILE_MAX,
            "checkpoint",
        )?;
        let family = crate::imitate::format_family(PPO_CHECKPOINT_FORMAT);
        Ok(crate::imitate::leading_format(&bytes).is_some_and(|f| f.starts_with(family)))
    }
}

/// A stage of a run as the model card tells it (`Ppo::stage_spans`).
#[derive(Clone, Copy, Debug)]
pub struct StageSpan<'a> {
    pub first: u64,
    pub last: u64,
    pub ppo: &'a PpoConfig,
    /// The checkpoint it started from.
    pub init: &'a str,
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
    /// The run's earlier stages (see `PpoCheckpoint::stages`).
    pub stages: Vec<PpoStage>,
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

/// The rewards of one robot's decisions in rollout `ro`, whose delivery credits are `credit`
/// (`Rollout::credit`, that robot's steps): `share` of each decision's own credit at that
/// decision, less `share` of the expert's completion over the robots at the last (so the
/// credited parts of all robots sum to the completion less the expert's); and `1 - share` of
/// the episode's completion less the expert's on the same scenario at the last decision
/// (the scenario's difficulty, std 8 points between scenarios, is taken out of the return,
/// the optimum is unchanged: a constant per scenario).
pub fn rewards_of(credit: &[f64], share: f64, ro: &Rollout) -> Vec<f64> {
    let mut rewards: Vec<f64> = credit.iter().map(|&c| share * c).collect();
    if let Some(last) = rewards.last_mut() {
        *last += (1.0 - share) * (ro.completion - ro.expert_completion)
            - share * ro.expert_completion / f64::from(ro.robots.max(1));
    }
    rewards
}

/// The weight of each of an iteration's rollouts (`rollouts[i]` is rollout `first + i` of the
/// run, in world `cell(first + i)`): `(m / E)^hard`, `E` the rollout's expert completion and
/// `m` the mean of `E` over the rollouts of the same world in `rollouts`, both floored at
/// 0.01. The weights depend on the scenarios alone (not on the policy), so the objective is
/// the completion less the expert's over scenarios reweighted towards the ones the expert
/// finds hard; `hard = 0`: all 1. A world with one rollout in the iteration weighs it 1.
pub fn hard_weights(
    rollouts: &[Rollout],
    first: u64,
    cell: impl Fn(u64) -> usize,
    hard: f64,
) -> Vec<f64> {
    if hard == 0.0 {
        return vec![1.0; rollouts.len()];
    }
    let cells: Vec<usize> = (0..rollouts.len() as u64)
        .map(|i| cell(first + i))
        .collect();
    let floor = |e: f64| e.max(0.01);
    // Each world's sum and count of expert completions, in rollout order.
    let mut worlds: std::collections::HashMap<usize, (f64, usize)> = Default::default();
    for (ro, &c) in rollouts.iter().zip(&cells) {
        let w = worlds.entry(c).or_default();
        *w = (w.0 + ro.expert_completion, w.1 + 1);
    }
    rollouts
        .iter()
        .zip(&cells)
        .map(|(ro, c)| {
            let (sum, n) = worlds[c];
            (floor(sum / n as f64) / floor(ro.expert_completion)).powf(hard)
        })
        .collect()
}

/// A decision of the update: the rollout step with its advantage and return.
struct Item<'a> {
    step: &'a Step,
    adv: f32,
    ret: f32,
}

impl Ppo {
    /// A new run from an imitation checkpoint (its configuration and weights): the run's
    /// checkpoint of iteration 0.
    pub fn from_imitation(c: Checkpoint, ppo: PpoConfig, init: String) -> anyhow::Result<Ppo> {
        Ppo::from_weights(c.config, c.weights, ppo, init)
    }

    /// A new run from a network's configuration and weights (an imitation checkpoint's, or a
    /// policy file's): a new critic and new optimiser moments, the run's iteration 0.
    pub fn from_weights(
        config: TrainConfig,
        weights: Vec<Vec<f32>>,
        ppo: PpoConfig,
        init: String,
    ) -> anyhow::Result<Ppo> {
        let net = Net::with_weights(config.spec()?, &weights)?;
        let critic = Critic::new(mix(config.seed, ppo.seed, 0xC417))?;
        Ppo::resume(PpoCheckpoint {
            format: PPO_CHECKPOINT_FORMAT.to_string(),
            adam: Adam::new(ppo.lr, &net.params),
            critic: critic.weights()?,
            critic_adam: Adam::new(ppo.critic_lr, &critic.params),
            config,
            ppo,
            init,
            iteration: 0,
            weights,
            curve: Vec::new(),
            stages: Vec::new(),
        })
    }

    /// A new stage of a PPO run (`--init PPO.ckpt`): the run goes on from its checkpoint (its
    /// weights, critic, optimiser moments, iteration count and curve) with the settings `ppo`
    /// (the optimisers take its learning rates); the finished stage is kept in `stages`, and
    /// the rollout scenarios continue after the ones it used.
    pub fn continued(c: PpoCheckpoint, ppo: PpoConfig, init: String) -> anyhow::Result<Ppo> {
        let mut c = c;
        c.stages.push(PpoStage {
            ppo: std::mem::replace(&mut c.ppo, ppo),
            init: std::mem::replace(&mut c.init, init),
            until: c.iteration,
        });
        c.adam.lr = c.ppo.lr;
        c.critic_adam.lr = c.ppo.critic_lr;
        Ppo::resume(c)
    }

    /// A run continued from its checkpoint: the same run.
    pub fn resume(c: PpoCheckpoint) -> anyhow::Result<Ppo> {
        let net = Net::with_weights(c.config.spec()?, &c.weights)?;
        let critic = Critic::with_weights(&c.critic)?;
        anyhow::ensure!(
            c.adam.m.len() == net.params.len() && c.critic_adam.m.len() == critic.params.len(),
            "checkpoint optimiser state does not fit the networks"
        );
        anyhow::ensure!(c.ppo.episodes > 0, "episodes must be >= 1");
        anyhow::ensure!(c.ppo.minibatch > 0, "the minibatch must be >= 1");
        let seconds_before = c.curve.last().map_or(0.0, |p| p.seconds);
        Ok(Ppo {
            config: c.config,
            ppo: c.ppo,
            init: c.init,
            net,
            adam: c.adam,
            critic,
            critic_adam: c.critic_adam,
            iteration: c.iteration,
            curve: c.curve,
            stages: c.stages,
            last: Vec::new(),
            started: Instant::now(),
            seconds_before,
        })
    }

    /// Every stage of the run so far, the current one last: its iterations (counted from 1;
    /// the current stage's last is the run's count, so it may be empty), settings and start.
    pub fn stage_spans(&self) -> Vec<StageSpan<'_>> {
        let mut spans = Vec::with_capacity(self.stages.len() + 1);
        let mut first = 1;
        let finished = self
            .stages
            .iter()
            .map(|s| (s.until, &s.ppo, s.init.as_str()));
        for (last, ppo, init) in finished.chain([(self.iteration, &self.ppo, self.init.as_str())]) {
            spans.push(StageSpan {
                first,
                last,
                ppo,
                init,
            });
            first = last + 1;
        }
        spans
    }

    /// The number over the run of the next iteration's first rollout: each stage's
    /// iterations times its `episodes`.
    pub fn first_rollout(&self) -> u64 {
        self.stage_spans()
            .iter()
            .map(|s| (s.last + 1 - s.first) * s.ppo.episodes as u64)
            .sum()
    }

    /// The iteration (counted from 1) at which the current stage started.
    pub fn stage_start(&self) -> u64 {
        self.stage_spans().last().map_or(1, |s| s.first)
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
        let first = self.first_rollout();
        let rollouts = rollouts(&self.net, &self.config, &self.ppo, first)?;
        let cells = self.ppo.cells.len().max(1) as u64;
        let weights = hard_weights(&rollouts, first, |n| (n % cells) as usize, self.ppo.hard);
        let mean = |f: fn(&Rollout) -> f64| {
            100.0 * rollouts.iter().map(f).sum::<f64>() / rollouts.len().max(1) as f64
        };
        let completion = mean(|r| r.completion);
        let expert_completion = mean(|r| r.expert_completion);
        // Per-robot trajectories and their advantages.
        let mut items: Vec<Item<'_>> = Vec::new();
        for (ro, &weight) in rollouts.iter().zip(&weights) {
            let robots = ro.steps.iter().map(|s| s.robot + 1).max().unwrap_or(0);
            for k in 0..robots {
                let (traj, credit): (Vec<&Step>, Vec<f64>) = ro
                    .steps
                    .iter()
                    .zip(&ro.credit)
                    .filter(|(s, _)| s.robot == k)
                    .unzip();
                if traj.is_empty() {
                    continue;
                }
                let values = self.values(&traj)?;
                let mut rewards = rewards_of(&credit, self.ppo.credit, ro);
                rewards.iter_mut().for_each(|r| *r *= weight);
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
            expert_completion,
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
                    Kind::Residual => gaussian_terms(
                        &output(&out, "log_factor")?,
                        &output(&out, "log_factor_std")?,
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
            stages: self.stages.clone(),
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
        "iteration,rollout_completion,expert_completion,policy_loss,value_loss,entropy,\
         clip_fraction,decisions,policy_decisions,seconds\n",
    );
    for p in curve {
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{:.3}\n",
            p.iteration,
            p.completion,
            p.expert_completion,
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
