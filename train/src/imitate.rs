//! Imitation of the expert (the first stage of training, issue 5): the incentive policy's
//! `weight_mean` regressed onto the expert incentive on the edges the model sees (log scale,
//! since the matching only compares weights), `weight_std` onto a tenth of it (a small spread
//! for `--sample`), and the direct policy's `scores` trained on the expert's choices
//! (cross-entropy). Steps are seeded and stateless (the batch of step s is a hash of the seed
//! and s), and a checkpoint holds the weights, the optimiser and the curve, so a resumed run is
//! the same run. [`drive`] is `mrta train`'s imitation run.

use std::io::IsTerminal as _;
use std::path::Path;
use std::time::Instant;

use candle_core::Tensor;
use mrta_common::files::write_atomic;
use mrta_common::preset::Preset;
use mrta_common::topology::TdParams;
use mrta_policy::arch::{Arch, ArchSpec, Hyper};
use mrta_policy::contract::{Kind, Size, TaskGraph};
use serde::{Deserialize, Serialize};

use crate::adam::Adam;
use crate::backend::Net;
use crate::cli::{PolicyKind, TrainArgs};
use crate::data::{self, batch, Sample, Teacher};
use crate::eval::{HELD_OUT_SEED, VALIDATION_SEED};
use crate::output::{self, sibling, write_policy, Card, Report};
use crate::plot::Series;
use crate::ppo::{cell_of, RolloutCell};

/// Everything that defines a training run (kept in its checkpoints).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    pub arch: String,
    pub hyper: Hyper,
    pub preset: String,
    pub tasks: usize,
    pub robots: u32,
    /// Training scenarios: seeds 0..scenarios.
    pub scenarios: usize,
    /// Validation scenarios: seeds from [`VALIDATION_SEED`].
    pub validation: usize,
    pub batch: usize,
    pub lr: f64,
    /// Seed of the initial weights and of the batches.
    pub seed: u64,
    /// The topological task graph's parameters (CAPAM-TD); `None`: the feature task graph.
    /// Absent from the checkpoints of earlier builds, which all read the feature graph.
    #[serde(default)]
    pub td: Option<TdParams>,
}

impl TrainConfig {
    /// The task graph the policy reads.
    pub fn task_graph(&self) -> anyhow::Result<TaskGraph> {
        Ok(match self.td {
            None => TaskGraph::Feature,
            // Checked again: a checkpoint is a file that may have been edited.
            Some(td) => TaskGraph::Topological(
                TdParams::new(td.radius, td.hops).map_err(|e| anyhow::anyhow!("td: {e}"))?,
            ),
        })
    }

    pub fn arch(&self) -> anyhow::Result<Arch> {
        Arch::parse(&self.arch).ok_or_else(|| {
            anyhow::anyhow!(
                "unknown architecture {:?}; known: {}",
                self.arch,
                Arch::names()
            )
        })
    }

    pub fn preset(&self) -> anyhow::Result<Preset> {
        Preset::ALL
            .into_iter()
            .find(|p| p.name() == self.preset)
            .ok_or_else(|| {
                anyhow::anyhow!("unknown preset {:?}; known: bigcam, capamtd", self.preset)
            })
    }

    /// `ARCH PRESET TxR`, for the progress messages.
    pub fn label(&self) -> String {
        format!(
            "{} {} {}x{}",
            self.arch, self.preset, self.tasks, self.robots
        )
    }

    pub fn spec(&self) -> anyhow::Result<ArchSpec> {
        Ok(ArchSpec {
            arch: self.arch()?,
            hyper: self.hyper,
            tasks: Size::Fixed(self.tasks),
            robots: Size::Fixed(self.robots as usize),
            task_graph: self.task_graph()?,
            seed: self.seed,
        })
    }
}

/// One point of the training curve.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    pub step: u64,
    /// Mean training loss over the steps since the previous point.
    pub train_loss: f64,
    pub validation_loss: f64,
    /// Direct: share of validation decisions where the argmax is the teacher's choice.
    /// Incentive: share of validation edges whose mean is within 10 % of the expert's.
    /// Residual: the same of its factor against 1; taught by another teacher than the expert,
    /// the share of the decisions where the teacher's choice differs from the expert's in which
    /// the deciding robot's log factors favour the teacher's task.
    pub validation_agreement: f64,
    /// Training wall time so far (seconds, summed over resumed sessions).
    pub seconds: f64,
}

/// A resumable state of a run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Checkpoint {
    pub format: String,
    pub config: TrainConfig,
    pub step: u64,
    pub weights: Vec<Vec<f32>>,
    pub adam: Adam,
    pub curve: Vec<CurvePoint>,
    /// Who labelled the samples (version 3).
    pub teacher: Teacher,
    /// The worlds of the samples, taken in turn (version 3; empty: the configuration's).
    pub cells: Vec<RolloutCell>,
    /// The share of each batch drawn from the samples where the teacher's choice is not the
    /// expert's (version 4; 0: every sample drawn uniformly).
    pub deviations: f64,
    /// The policy (`--policy` value) whose episodes' states the lookahead also labelled
    /// (DAgger; version 4).
    pub follow: Option<String>,
}

/// A version 3 checkpoint: a version 4 one without `deviations` and `follow` (uniform batches
/// on the teacher's own episodes). The old formats mirror their binary layouts field by field.
#[derive(Serialize, Deserialize)]
pub(crate) struct CheckpointV3 {
    pub(crate) _format: String,
    pub(crate) config: TrainConfig,
    pub(crate) step: u64,
    pub(crate) weights: Vec<Vec<f32>>,
    pub(crate) adam: Adam,
    pub(crate) curve: Vec<CurvePoint>,
    pub(crate) teacher: Teacher,
    pub(crate) cells: Vec<RolloutCell>,
}

/// A version 2 file is a version 3 one taught by the expert, on the configuration's world.
impl From<CheckpointV2> for CheckpointV3 {
    fn from(c: CheckpointV2) -> Self {
        CheckpointV3 {
            _format: c._format,
            config: c.config,
            step: c.step,
            weights: c.weights,
            adam: c.adam,
            curve: c.curve,
            teacher: Teacher::Expert,
            cells: Vec::new(),
        }
    }
}

/// A version 3 file is a version 4 one with uniform batches on the teacher's own episodes.
impl From<CheckpointV3> for Checkpoint {
    fn from(c: CheckpointV3) -> Self {
        Checkpoint {
            format: CHECKPOINT_FORMAT.to_string(),
            config: c.config,
            step: c.step,
            weights: c.weights,
            adam: c.adam,
            curve: c.curve,
            teacher: c.teacher,
            cells: c.cells,
            deviations: 0.0,
            follow: None,
        }
    }
}

/// A version 2 checkpoint: a version 3 one without `teacher` (its samples were the expert's).
#[derive(Serialize, Deserialize)]
pub(crate) struct CheckpointV2 {
    pub(crate) _format: String,
    pub(crate) config: TrainConfig,
    pub(crate) step: u64,
    pub(crate) weights: Vec<Vec<f32>>,
    pub(crate) adam: Adam,
    pub(crate) curve: Vec<CurvePoint>,
}

/// Version 4: the checkpoint keeps the share of its batches drawn from the teacher's
/// deviations and the policy whose states the teacher labelled too; version 3 files (which
/// name their teacher and cells) are read with uniform batches and no followed policy,
/// version 2 files (the hyperparameters have `mlp_width`) as taught by the expert too;
/// version 1 files are refused by name (the binary layout has no room for new fields).
pub const CHECKPOINT_FORMAT: &str = "mrta-train-checkpoint-4";
const CHECKPOINT_FORMAT_V3: &str = "mrta-train-checkpoint-3";
const CHECKPOINT_FORMAT_V2: &str = "mrta-train-checkpoint-2";

/// Refuses, by name, a checkpoint of another version of the `current` format (its family:
/// `current` without the version number). The format string is a checkpoint's first field,
/// read alone: the rest of an older file would be misread, not refused.
pub fn refuse_other_version(bytes: &[u8], path: &Path, current: &str) -> anyhow::Result<()> {
    if let Some(format) = leading_format(bytes) {
        if format != current && format.starts_with(format_family(current)) {
            anyhow::bail!(
                "checkpoint {}: format {format:?}, this build reads {current:?} (a checkpoint \
                 of an older build: resume it with that build, or train again)",
                path.display()
            );
        }
    }
    Ok(())
}

/// A checkpoint's first field, its format string (`None` if the bytes do not start with one).
pub fn leading_format(bytes: &[u8]) -> Option<String> {
    postcard::take_from_bytes::<String>(bytes)
        .ok()
        .map(|(f, _)| f)
}

/// A format's family: the format string without its version number.
pub fn format_family(format: &str) -> &str {
    format.trim_end_matches(|c: char| c.is_ascii_digit())
}

impl Checkpoint {
    pub fn load(path: &Path) -> anyhow::Result<Checkpoint> {
        let bytes = mrta_common::files::read_bounded(
            path,
            mrta_common::files::POLICY_FILE_MAX,
            "checkpoint",
        )?;
        let format = leading_format(&bytes);
        let older = |version: &str, e: postcard::Error| {
            anyhow::anyhow!("checkpoint {}: not a {version} file ({e})", path.display())
        };
        match format.as_deref() {
            Some(CHECKPOINT_FORMAT_V2) => {
                let c: CheckpointV2 =
                    postcard::from_bytes(&bytes).map_err(|e| older(CHECKPOINT_FORMAT_V2, e))?;
                return Ok(CheckpointV3::from(c).into());
            }
            Some(CHECKPOINT_FORMAT_V3) => {
                let c: CheckpointV3 =
                    postcard::from_bytes(&bytes).map_err(|e| older(CHECKPOINT_FORMAT_V3, e))?;
                return Ok(c.into());
            }
            _ => {}
        }
        refuse_other_version(&bytes, path, CHECKPOINT_FORMAT)?;
        let c: Checkpoint = postcard::from_bytes(&bytes).map_err(|e| {
            anyhow::anyhow!(
                "checkpoint {}: not a {CHECKPOINT_FORMAT} file ({e})",
                path.display()
            )
        })?;
        anyhow::ensure!(
            c.format == CHECKPOINT_FORMAT,
            "checkpoint {}: format {:?}, this build reads {CHECKPOINT_FORMAT:?}",
            path.display(),
            c.format
        );
        Ok(c)
    }

    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        let bytes = postcard::to_stdvec(self)?;
        Ok(write_atomic(path, bytes)?)
    }
}

/// Refuses a share of batches drawn from the teacher's deviations that cannot be drawn, and a
/// policy to follow without a teacher to label its states.
fn check_taught(teacher: Teacher, deviations: f64, follow: Option<&str>) -> anyhow::Result<()> {
    if let Some(policy) = follow {
        anyhow::ensure!(
            teacher != Teacher::Expert,
            "--follow {policy}: the states of another policy's episodes are labelled by the \
             lookahead (--teacher lookahead[:K]); the expert's labels are its own episodes'"
        );
    }
    anyhow::ensure!(
        (0.0..1.0).contains(&deviations),
        "--deviations {deviations}: the share of each batch drawn from the teacher's deviations \
         must be at least 0 and below 1"
    );
    anyhow::ensure!(
        deviations == 0.0 || teacher != Teacher::Expert,
        "--deviations {deviations}: batches can draw the teacher's deviations only from another \
         teacher than the expert (the expert never deviates from itself; see --teacher)"
    );
    Ok(())
}

/// Who labels the samples, where, how often batches draw the teacher's deviations, and whose
/// episodes' states the teacher labels too.
struct Taught {
    teacher: Teacher,
    cells: Vec<RolloutCell>,
    deviations: f64,
    follow: Option<String>,
}

/// An imitation run in progress.
pub struct Trainer {
    pub config: TrainConfig,
    pub teacher: Teacher,
    pub cells: Vec<RolloutCell>,
    /// The share of each batch drawn from `differing` (0: none beyond the uniform draws).
    pub deviations: f64,
    /// The policy whose episodes' states the teacher labelled too (DAgger).
    pub follow: Option<String>,
    pub net: Net,
    pub adam: Adam,
    pub step: u64,
    pub curve: Vec<CurvePoint>,
    train: Vec<Sample>,
    /// The training samples where the teacher's choice is not the expert's (indices).
    differing: Vec<usize>,
    validation: Vec<Sample>,
    /// Loss sum and count since the last curve point.
    pending: (f64, u64),
    started: Instant,
    seconds_before: f64,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("config", &self.config)
            .field("step", &self.step)
            .finish_non_exhaustive()
    }
}

/// splitmix64 of (seed, step, j): the batch of a step depends on nothing else.
fn pick(seed: u64, step: u64, j: u64, n: usize) -> usize {
    let mut z =
        seed ^ step.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ j.wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z % n as u64) as usize
}

/// The margin by which a residual taught by the lookahead learns to favour the teacher's
/// task over the expert's in the deciding robot's log factors.
const RESIDUAL_MARGIN: f64 = 1.0;

/// The imitation loss of a batch, and the agreement measure of [`CurvePoint`] as (agreeing,
/// out of): a residual taught by another teacher than the expert counts its differing samples
/// (`taught`), everything else every sample (or edge share).
fn loss(net: &mut Net, b: &data::Batch, taught: bool) -> anyhow::Result<(Tensor, f64, f64)> {
    let size = b.differs.dims1()?.max(1) as f64;
    let out = net.forward(&b.inputs)?;
    match net.kind {
        Kind::Incentive => {
            let mask = &b.edge_mask;
            let n = mask.sum_all()?.maximum(1.0)?;
            let target = b.edges.maximum(1e-4)?.log()?;
            let mean = out
                .get("weight_mean")
                .ok_or_else(|| anyhow::anyhow!("no weight_mean"))?
                .log()?;
            let std = out
                .get("weight_std")
                .ok_or_else(|| anyhow::anyhow!("no weight_std"))?
                .log()?;
            let dm = (&mean - &target)?;
            let em = (dm.sqr()? * mask)?.sum_all()?.broadcast_div(&n)?;
            let ds = (std - (&target + 0.1f64.ln())?)?;
            let es = (ds.sqr()? * mask)?.sum_all()?.broadcast_div(&n)?;
            let agree = within_10_percent(&dm, mask, &n)?;
            Ok(((em + (es * 0.1)?)?, agree * size, size))
        }
        Kind::Residual => {
            // The expert is a log factor of 0 on every edge: the untrained residual network
            // already is the expert, so with the expert as the teacher this loss starts (and
            // stays) at 0; PPO trains it. With another teacher, where its choice is not the
            // expert's, the deciding robot's row (row 0) is pushed to favour the teacher's
            // task over the expert's by a margin: softplus(margin - (lf[teacher] -
            // lf[expert])), a missing side (no task) counting 0; mean over the batch.
            let mask = &b.edge_mask;
            let n = mask.sum_all()?.maximum(1.0)?;
            let lf = out
                .get("log_factor")
                .ok_or_else(|| anyhow::anyhow!("no log_factor"))?;
            let el = (lf.sqr()? * mask)?.sum_all()?.broadcast_div(&n)?;
            let own = lf.narrow(1, 0, 1)?.squeeze(1)?; // [B, T]
            let gap = ((&own * &b.raise)?.sum(1)? - (&own * &b.lower)?.sum(1)?)?; // [B]
            let soft = softplus(&(gap.neg()? + RESIDUAL_MARGIN)?)?;
            let dev = ((soft * &b.differs)?.sum_all()? / size)?;
            if !taught {
                let agree = within_10_percent(lf, mask, &n)?;
                return Ok(((el + dev)?, agree * size, size));
            }
            let differing = f64::from(b.differs.sum_all()?.to_scalar::<f32>()?);
            let right = gap.gt(0.0)?.to_dtype(candle_core::DType::F32)?;
            let right = f64::from((right * &b.differs)?.sum_all()?.to_scalar::<f32>()?);
            Ok(((el + dev)?, right, differing))
        }
        Kind::Direct => {
            let scores = out
                .get("scores")
                .ok_or_else(|| anyhow::anyhow!("no scores"))?;
            let picked = scores.gather(&b.choice, 1)?; // [B, 1]
            let nll = picked.mean_all()?.neg()?;
            let best = scores.argmax_keepdim(1)?; // [B, 1] u32
            let agree = best
                .eq(&b.choice)?
                .to_dtype(candle_core::DType::F32)?
                .mean_all()?
                .to_scalar::<f32>()?;
            Ok((nll, f64::from(agree) * size, size))
        }
    }
}

/// ln(1 + e^x), without overflow for large x.
fn softplus(x: &Tensor) -> candle_core::Result<Tensor> {
    x.relu()? + ((x.abs()?.neg()?.exp()? + 1.0)?.log()?)
}

/// Runs `f` on chunks of at most `size` samples.
fn chunks(samples: &[Sample], size: usize) -> impl Iterator<Item = Vec<&Sample>> {
    samples.chunks(size.max(1)).map(|c| c.iter().collect())
}

impl Trainer {
    /// A new run: records the teacher's samples and draws the initial weights.
    pub fn new(
        config: TrainConfig,
        teacher: Teacher,
        cells: Vec<RolloutCell>,
        deviations: f64,
        follow: Option<String>,
    ) -> anyhow::Result<Trainer> {
        let spec = config.spec()?;
        let net = Net::new(spec)?;
        let adam = Adam::new(config.lr, &net.params);
        let taught = Taught {
            teacher,
            cells,
            deviations,
            follow,
        };
        Trainer::with_state(config, taught, net, adam, 0, Vec::new())
    }

    /// A run continued from its checkpoint.
    pub fn resume(c: Checkpoint) -> anyhow::Result<Trainer> {
        let spec = c.config.spec()?;
        let net = Net::with_weights(spec, &c.weights)?;
        anyhow::ensure!(
            c.adam.m.len() == net.params.len(),
            "checkpoint optimiser state has {} tensors, the network {}",
            c.adam.m.len(),
            net.params.len()
        );
        let taught = Taught {
            teacher: c.teacher,
            cells: c.cells,
            deviations: c.deviations,
            follow: c.follow,
        };
        Trainer::with_state(c.config, taught, net, c.adam, c.step, c.curve)
    }

    fn with_state(
        config: TrainConfig,
        taught: Taught,
        net: Net,
        adam: Adam,
        step: u64,
        curve: Vec<CurvePoint>,
    ) -> anyhow::Result<Trainer> {
        anyhow::ensure!(config.batch > 0, "batch must be >= 1");
        anyhow::ensure!(config.scenarios > 0, "scenarios must be >= 1");
        // The seed ranges of training, validation and held-out scenarios must stay apart.
        anyhow::ensure!(
            config.scenarios as u64 <= VALIDATION_SEED
                && config.validation as u64 <= HELD_OUT_SEED - VALIDATION_SEED,
            "at most {VALIDATION_SEED} training and {} validation scenarios (their seeds would \
             reach the next range)",
            HELD_OUT_SEED - VALIDATION_SEED
        );
        let Taught {
            teacher,
            cells,
            deviations,
            follow,
        } = taught;
        check_taught(teacher, deviations, follow.as_deref())?;
        let followed = match &follow {
            Some(policy) => Some(
                mrta_policy::PolicySpec::parse(policy, mrta_policy::Sampling::default())
                    .map_err(|e| anyhow::anyhow!("--follow {policy}: {e}"))?,
            ),
            None => None,
        };
        let (t, r) = (config.tasks, config.robots);
        let graph = config.task_graph()?;
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        let worlds = |first: u64, count: usize| -> anyhow::Result<Vec<mrta_common::Scenario>> {
            (0..count as u64)
                .map(|n| {
                    let (preset, tasks, robots) = cell_of(&cells, &config, n)?;
                    Ok(preset.generate(tasks, robots, first + n))
                })
                .collect()
        };
        let started = Instant::now();
        let last = std::sync::Mutex::new(0.0f64);
        let show = |what: &'static str| {
            let (started, last) = (&started, &last);
            move |done: usize, total: usize| {
                let s = started.elapsed().as_secs_f64();
                if let Ok(mut last) = last.lock() {
                    if done == total || s - *last >= 10.0 {
                        *last = s;
                        eprintln!("labelling {what} scenarios: {done}/{total} ({s:.0} s)");
                    }
                }
            }
        };
        let train = data::samples(
            teacher,
            &worlds(0, config.scenarios)?,
            t,
            r as usize,
            graph,
            followed.as_ref(),
            threads,
            &show("training"),
        );
        let validation = data::samples(
            teacher,
            &worlds(VALIDATION_SEED, config.validation)?,
            t,
            r as usize,
            graph,
            followed.as_ref(),
            threads,
            &show("validation"),
        );
        // Labels the architecture cannot output (the busy CapAM's waits at home) are left out.
        let arch = config.arch()?;
        let learnable = |v: Vec<Sample>| -> Vec<Sample> {
            v.into_iter().filter(|s| !s.masked_for(arch)).collect()
        };
        let (train, validation) = (learnable(train), learnable(validation));
        anyhow::ensure!(
            !train.is_empty(),
            "the {teacher} made no recordable decision on {} training scenarios",
            config.scenarios
        );
        let seconds_before = curve.last().map_or(0.0, |p| p.seconds);
        let differing: Vec<usize> = (0..train.len()).filter(|&i| train[i].deviates()).collect();
        anyhow::ensure!(
            deviations == 0.0 || !differing.is_empty(),
            "the {teacher} never chose otherwise than the expert on {} training scenarios: no \
             deviation to draw batches from",
            config.scenarios
        );
        Ok(Trainer {
            config,
            teacher,
            cells,
            deviations,
            follow,
            net,
            adam,
            step,
            curve,
            train,
            differing,
            validation,
            pending: (0.0, 0),
            started: Instant::now(),
            seconds_before,
        })
    }

    pub fn train_samples(&self) -> usize {
        self.train.len()
    }
    pub fn validation_samples(&self) -> usize {
        self.validation.len()
    }
    /// Training samples where the teacher's choice is not the expert's.
    pub fn differing_samples(&self) -> usize {
        self.differing.len()
    }

    /// Training sample `i`.
    pub fn sample(&self, i: usize) -> &Sample {
        &self.train[i]
    }

    /// The training samples of step `step`'s batch: its first `deviations x batch` (rounded)
    /// drawn from the teacher's deviations, the rest from every sample; a hash of the seed,
    /// the step and the slot, so a resumed run draws the same batches.
    pub fn batch_of(&self, step: u64) -> Vec<usize> {
        let (n, size) = (self.train.len(), self.config.batch);
        let from_differing = (self.deviations * size as f64).round() as usize;
        (0..size as u64)
            .map(|j| {
                if (j as usize) < from_differing {
                    let nd = self.differing.len();
                    self.differing[pick(self.config.seed, step, j, nd)]
                } else {
                    pick(self.config.seed, step, j, n)
                }
            })
            .collect()
    }

    /// One optimiser step; returns the batch loss.
    pub fn step(&mut self) -> anyhow::Result<f64> {
        let picked: Vec<&Sample> = self
            .batch_of(self.step)
            .into_iter()
            .map(|i| &self.train[i])
            .collect();
        let b = batch(&picked, self.config.tasks, self.config.robots as usize)?;
        let (l, _, _) = loss(&mut self.net, &b, self.teacher != Teacher::Expert)?;
        let grads = l.backward()?;
        self.adam.step(&self.net.params, &grads)?;
        self.step += 1;
        let v = f64::from(l.to_scalar::<f32>()?);
        self.pending.0 += v;
        self.pending.1 += 1;
        Ok(v)
    }

    /// Mean loss and agreement over the validation samples.
    pub fn validate(&mut self) -> anyhow::Result<(f64, f64)> {
        let validation = std::mem::take(&mut self.validation);
        let r = self.mean_loss(&validation);
        self.validation = validation;
        r
    }

    /// Mean loss and agreement over every training sample (no update).
    pub fn training_loss(&mut self) -> anyhow::Result<(f64, f64)> {
        let train = std::mem::take(&mut self.train);
        let r = self.mean_loss(&train);
        self.train = train;
        r
    }

    /// Mean loss (weighted by chunk size) and agreement (agreeing over counted, summed over
    /// the chunks; NaN when nothing counts) over `samples`.
    fn mean_loss(&mut self, samples: &[Sample]) -> anyhow::Result<(f64, f64)> {
        let (mut sum, mut agree, mut of, mut count) = (0.0, 0.0, 0.0, 0usize);
        let (t, r) = (self.config.tasks, self.config.robots as usize);
        let taught = self.teacher != Teacher::Expert;
        for chunk in chunks(samples, 64) {
            let b = batch(&chunk, t, r)?;
            let (l, right, counted) = loss(&mut self.net, &b, taught)?;
            sum += f64::from(l.to_scalar::<f32>()?) * chunk.len() as f64;
            agree += right;
            of += counted;
            count += chunk.len();
        }
        if count == 0 {
            return Ok((f64::NAN, f64::NAN));
        }
        let agreement = if of > 0.0 { agree / of } else { f64::NAN };
        Ok((sum / count as f64, agreement))
    }

    /// Adds a curve point (validation now, training loss since the last point).
    pub fn record(&mut self) -> anyhow::Result<CurvePoint> {
        let (validation_loss, validation_agreement) = self.validate()?;
        let train_loss = if self.pending.1 > 0 {
            self.pending.0 / self.pending.1 as f64
        } else {
            f64::NAN
        };
        self.pending = (0.0, 0);
        let p = CurvePoint {
            step: self.step,
            train_loss,
            validation_loss,
            validation_agreement,
            seconds: self.seconds(),
        };
        self.curve.push(p.clone());
        Ok(p)
    }

    /// Training wall time of the run so far.
    pub fn seconds(&self) -> f64 {
        self.seconds_before + self.started.elapsed().as_secs_f64()
    }

    pub fn checkpoint(&self) -> anyhow::Result<Checkpoint> {
        Ok(Checkpoint {
            format: CHECKPOINT_FORMAT.to_string(),
            config: self.config.clone(),
            step: self.step,
            weights: self.net.weights()?,
            adam: self.adam.clone(),
            curve: self.curve.clone(),
            teacher: self.teacher,
            cells: self.cells.clone(),
            deviations: self.deviations,
            follow: self.follow.clone(),
        })
    }
}

/// The training curve as CSV.
pub fn curve_csv(curve: &[CurvePoint]) -> String {
    let mut s = String::from("step,train_loss,validation_loss,validation_agreement,seconds\n");
    for p in curve {
        s.push_str(&format!(
            "{},{},{},{},{:.3}\n",
            p.step, p.train_loss, p.validation_loss, p.validation_agreement, p.seconds
        ));
    }
    s
}

/// Progress on standard error: a bar on a terminal, a line per tenth of the run otherwise.
struct Progress {
    tty: bool,
    total: u64,
    last_decile: u64,
}

impl Progress {
    fn show(&mut self, step: u64, loss: f64, val: Option<f64>, seconds: f64, first: u64) {
        let done = step.saturating_sub(first).max(1);
        let rate = done as f64 / seconds.max(1e-9);
        let eta = (self.total.saturating_sub(step)) as f64 / rate.max(1e-9);
        let val = val.map_or(String::new(), |v| format!(" val {v:.4}"));
        if self.tty {
            let width = 30;
            let filled = (width as u64 * step / self.total.max(1)) as usize;
            eprint!(
                "\r[{}{}] step {step}/{} loss {loss:.4}{val} {rate:.1} step/s eta {eta:.0} s   ",
                "=".repeat(filled),
                " ".repeat(width - filled.min(width)),
                self.total
            );
        } else {
            let decile = 10 * step / self.total.max(1);
            if decile > self.last_decile || step == self.total {
                self.last_decile = decile;
                eprintln!(
                    "step {step}/{} loss {loss:.4}{val} {rate:.1} step/s",
                    self.total
                );
            }
        }
    }
}

/// The configuration of a new imitation run.
fn config_of(args: &TrainArgs) -> TrainConfig {
    let arch = args.arch.clone().unwrap_or_else(|| {
        match args.kind {
            Some(PolicyKind::Incentive) => "bigcam",
            Some(PolicyKind::Residual) => "bigcam-residual",
            Some(PolicyKind::Direct) | None => "capam",
        }
        .to_string()
    });
    TrainConfig {
        arch,
        hyper: Hyper {
            hidden: args.hidden,
            layers: args.layers,
            mlp_width: args.mlp_width,
            ..Hyper::PAPER
        },
        preset: args.preset.clone(),
        tasks: args.tasks,
        robots: args.robots,
        scenarios: args.scenarios,
        validation: args.validation,
        batch: args.batch,
        lr: args.lr.unwrap_or(1e-3),
        seed: args.seed,
        td: match args.graph.task_graph {
            mrta_policy::cli::TaskGraphKind::Feature => None,
            mrta_policy::cli::TaskGraphKind::Topological => Some(TdParams {
                radius: args.graph.td_radius,
                hops: args.graph.td_hops,
            }),
        },
    }
}

/// `mrta train` (imitation): a new run or `--resume`, steps up to `--steps` with a curve point
/// every `--log-every` and a checkpoint every `--checkpoint-every`, then the policy file with
/// its model card and the held-out evaluation.
pub fn drive(args: &TrainArgs, command: &str) -> anyhow::Result<Report> {
    let ckpt = sibling(&args.out, "ckpt");
    let mut trainer = match &args.resume {
        Some(path) => {
            let c = Checkpoint::load(path)?;
            eprintln!(
                "resuming {} at step {} (its configuration: {})",
                path.display(),
                c.step,
                c.config.label()
            );
            if let Some(t) = args.teacher.filter(|&t| t != c.teacher) {
                anyhow::bail!(
                    "--teacher {t}: checkpoint {} was taught by {} (a resumed run keeps its \
                     teacher)",
                    path.display(),
                    c.teacher
                );
            }
            if let Some(f) = args
                .follow
                .as_ref()
                .filter(|f| c.follow.as_ref() != Some(*f))
            {
                anyhow::bail!(
                    "--follow {f}: checkpoint {} labelled the states of {} (a resumed run keeps \
                     them)",
                    path.display(),
                    c.follow.as_deref().unwrap_or("no other policy")
                );
            }
            if let Some(d) = args.deviations.filter(|&d| d != c.deviations) {
                anyhow::bail!(
                    "--deviations {d}: checkpoint {} draws {} of each batch from the teacher's \
                     deviations (a resumed run keeps its batches)",
                    path.display(),
                    c.deviations
                );
            }
            if !args.cells.is_empty() && args.cells != c.cells {
                anyhow::bail!(
                    "--cells: checkpoint {} draws its samples from {:?} (a resumed run keeps \
                     its cells)",
                    path.display(),
                    c.cells.iter().map(|c| c.to_string()).collect::<Vec<_>>()
                );
            }
            Trainer::resume(c)?
        }
        None => {
            let config = config_of(args);
            let kind = args
                .kind
                .ok_or_else(|| anyhow::anyhow!("a new imitation run needs --kind"))?;
            let kind_ok = matches!(
                (kind, config.arch.as_str()),
                (PolicyKind::Incentive, "bigcam")
                    | (
                        PolicyKind::Residual,
                        "bigcam-residual" | "bigcam-residual-centred"
                    )
                    | (PolicyKind::Direct, "capam" | "mlp")
            );
            anyhow::ensure!(
                kind_ok,
                "--arch {} does not give a {:?} policy (incentive: bigcam; residual: \
                 bigcam-residual, bigcam-residual-centred; direct: capam, mlp)",
                config.arch,
                kind
            );
            let teacher = args.teacher.unwrap_or(Teacher::Expert);
            anyhow::ensure!(
                teacher == Teacher::Expert || kind != PolicyKind::Incentive,
                "--teacher {teacher}: an incentive policy is fitted to the expert incentive, \
                 which no other teacher gives (teach a direct or residual policy)"
            );
            let deviations = args.deviations.unwrap_or(0.0);
            // Before the (long) labelling.
            check_taught(teacher, deviations, args.follow.as_deref())?;
            Trainer::new(
                config,
                teacher,
                args.cells.clone(),
                deviations,
                args.follow.clone(),
            )?
        }
    };
    eprintln!(
        "{} training samples ({} where the teacher's choice is not the expert's), {} \
         validation samples ({} episodes); {} parameters",
        trainer.train_samples(),
        trainer.differing_samples(),
        trainer.validation_samples(),
        trainer.teacher,
        trainer.net.parameter_count()
    );
    let first = trainer.step;
    let mut progress = Progress {
        tty: std::io::stderr().is_terminal(),
        total: args.steps,
        last_decile: 10 * first / args.steps.max(1),
    };
    let session = Instant::now();
    let mut last_val = trainer.curve.last().map(|p| p.validation_loss);
    if trainer.curve.is_empty() {
        trainer.record()?;
        if args.keep_checkpoints {
            trainer
                .checkpoint()?
                .save(&sibling(&args.out, "step000000.ckpt"))?;
        }
    }
    while trainer.step < args.steps {
        let loss = trainer.step()?;
        if trainer.step % args.log_every.max(1) == 0 || trainer.step == args.steps {
            last_val = Some(trainer.record()?.validation_loss);
            write_curve(&trainer, &args.out)?;
        }
        if trainer.step % args.checkpoint_every.max(1) == 0 || trainer.step == args.steps {
            let c = trainer.checkpoint()?;
            c.save(&ckpt)?;
            if args.keep_checkpoints {
                c.save(&sibling(
                    &args.out,
                    &format!("step{:06}.ckpt", trainer.step),
                ))?;
            }
        }
        progress.show(
            trainer.step,
            loss,
            last_val,
            session.elapsed().as_secs_f64(),
            first,
        );
    }
    if progress.tty {
        eprintln!();
    }
    trainer.checkpoint()?.save(&ckpt)?;
    write_curve(&trainer, &args.out)?;
    let seconds = trainer.seconds();
    // The policy file, then the held-out evaluation, then the model card in its metadata.
    let model = trainer.net.export()?;
    let c = &trainer.config;
    let card = Card {
        description: format!(
            "{} {} policy trained by imitation of {} {} (mrta train, {} steps, batch {}{}, lr \
             {}, {} training scenarios)",
            c.arch,
            trainer.net.kind.name(),
            match trainer.teacher.lookahead() {
                None => "the expert (BiG-MRTA)".to_string(),
                Some(opts) => format!(
                    "the one-step lookahead over the expert ({} candidate tasks per decision{}){}",
                    opts.candidates,
                    match opts.home_waits {
                        true => "",
                        false => ", no waits at home the expert would not make",
                    },
                    match &trainer.follow {
                        Some(p) => format!(
                            ", on its own episodes and on the states of {}'s (DAgger)",
                            output::card_file(std::path::Path::new(p))
                        ),
                        None => String::new(),
                    }
                ),
            },
            match (trainer.net.kind, trainer.teacher) {
                (Kind::Incentive, _) => "incentive weights",
                (Kind::Residual, Teacher::Expert) => "incentive weights (a log factor of 0)",
                (Kind::Residual, _) => "choices (as log factors of the expert incentive)",
                (Kind::Direct, _) => "choices",
            },
            trainer.step,
            c.batch,
            if trainer.deviations > 0.0 {
                format!(
                    " ({} of it the teacher's deviations from the expert)",
                    trainer.deviations
                )
            } else {
                String::new()
            },
            c.lr,
            c.scenarios
        ),
        trained_on: if trainer.cells.is_empty() {
            format!(
                "preset {} {}x{}, seeds 0..{}",
                c.preset, c.tasks, c.robots, c.scenarios
            )
        } else {
            let cells: Vec<String> = trainer.cells.iter().map(|c| c.to_string()).collect();
            format!(
                "preset {}, cells {} in turn (crop {}x{}), seeds 0..{}",
                c.preset,
                cells.join(","),
                c.tasks,
                c.robots,
                c.scenarios
            )
        },
        command,
        method: "imitation",
        train: vec![("steps", trainer.step.to_string())],
        seconds,
    };
    let evaluation = write_policy(model, &card, c, &args.out, args.eval)?;
    Ok(Report {
        steps: trainer.step,
        seconds,
        train_samples: trainer.train_samples(),
        evaluation,
    })
}

/// The imitation curve beside `out`: train and validation loss per step.
fn write_curve(trainer: &Trainer, out: &Path) -> anyhow::Result<()> {
    let curve = &trainer.curve;
    let pts = |f: fn(&CurvePoint) -> f64| -> Vec<(f64, f64)> {
        curve.iter().map(|p| (p.step as f64, f(p))).collect()
    };
    output::write_curve(
        out,
        &curve_csv(curve),
        &format!(
            "imitation: {} {}x{}",
            trainer.config.arch, trainer.config.tasks, trainer.config.robots
        ),
        "step",
        "loss",
        &[
            Series {
                name: "train loss".into(),
                points: pts(|p| p.train_loss),
            },
            Series {
                name: "validation loss".into(),
                points: pts(|p| p.validation_loss),
            },
        ],
    )
}

/// The share of the masked edges whose log-space error `d` is under ln 1.1 (within 10 %).
fn within_10_percent(d: &Tensor, mask: &Tensor, n: &Tensor) -> candle_core::Result<f64> {
    let close = (d
        .abs()?
        .lt(1.1f64.ln())?
        .to_dtype(candle_core::DType::F32)?
        * mask)?
        .sum_all()?
        .broadcast_div(n)?
        .to_scalar::<f32>()?;
    Ok(f64::from(close))
}
