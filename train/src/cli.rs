//! `mrta train`: the arguments, and the dispatch to the imitation run ([`crate::imitate::drive`])
//! or the PPO run ([`crate::ppo::drive`]); both leave checkpoints, the curve as CSV and SVG, and
//! the policy file with its model card and a held-out evaluation beside the expert and Feas-Rnd
//! ([`crate::output`]).

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use mrta_common::scenario::{MAX_ROBOTS, MAX_TASKS};
use mrta_policy::arch::Hyper;

pub use crate::output::{sibling, Report};

/// `--tasks`: 1 to [`MAX_TASKS`], the bound of a scenario.
fn parse_tasks(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if (1..=MAX_TASKS).contains(&n) => Ok(n),
        Ok(n) => Err(format!("expected 1 to {MAX_TASKS} tasks, got {n}")),
        Err(e) => Err(format!("expected a number of tasks, got {s:?}: {e}")),
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PolicyKind {
    /// Edge weights of the bigraph (BiG-CAM).
    Incentive,
    /// The next task directly (CapAM; or MLP with --arch mlp).
    Direct,
    /// A bounded correction of the expert incentive (ours; --arch bigcam-residual): the
    /// untrained policy is the expert, PPO (--method ppo) learns the corrections.
    Residual,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Method {
    /// Imitation of the expert (BiG-MRTA).
    Imitation,
    /// PPO on the local engine, from an imitation checkpoint (--init).
    Ppo,
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Training method: imitation of the expert, or PPO fine-tuning of an imitation
    /// checkpoint (--init) on the local engine.
    #[arg(long, value_enum, default_value_t = Method::Imitation)]
    pub method: Method,
    /// What the policy outputs (a new imitation run; --init and --resume keep theirs).
    #[arg(long, value_enum, required_unless_present_any = ["init", "resume"])]
    pub kind: Option<PolicyKind>,
    /// Architecture: bigcam (incentive); bigcam-residual or bigcam-residual-centred
    /// (residual); capam, capam-busy or mlp (direct). capam-busy (ours) is CapAM with the
    /// depot masked while the robot is home and a fed task is feasible: it never waits at
    /// home where it could serve (its imitation leaves out such labels). With --method ppo
    /// --init, the checkpoint's weights run under it if it has the same parameters (a capam
    /// checkpoint as capam-busy). Default: by --kind, else --init's.
    #[arg(long)]
    pub arch: Option<String>,
    /// Scenario preset of the training, validation and held-out scenarios.
    #[arg(long, default_value = "bigcam")]
    pub preset: String,
    /// Tasks per scenario (also the policy's fixed T), 1 to 100000.
    #[arg(long, default_value_t = 50, value_parser = parse_tasks)]
    pub tasks: usize,
    /// Robots per scenario (also the policy's fixed R), 1 to 10000.
    #[arg(
        long,
        default_value_t = 6,
        value_parser = clap::value_parser!(u32).range(1..=i64::from(MAX_ROBOTS))
    )]
    pub robots: u32,
    /// Optimiser steps in all (a resumed run continues up to this many).
    #[arg(long, default_value_t = 2000)]
    pub steps: u64,
    /// The trained policy file to write (.onnx); also names the checkpoint and curve files.
    #[arg(long)]
    pub out: PathBuf,
    /// Continue the run of this checkpoint (its configuration is kept; --steps may extend it).
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// Imitation: who labels the samples: `expert`, or `lookahead[:K]`, the one-step lookahead
    /// over the expert (K candidate tasks per decision, default 8, 0 all; never fewer tasks
    /// than the expert, typically more; about 0.1 s per 50x6 episode, 1.4 s per 100x12), or
    /// `lookahead-busy[:K]`, the same without trying a wait at home where the expert takes a
    /// task. A new imitation run of a direct or residual policy only (--resume keeps its own).
    /// [default: expert]
    #[arg(long)]
    pub teacher: Option<crate::data::Teacher>,
    /// Imitation taught by the lookahead: the share of each batch (0 to below 1) drawn from
    /// the samples where the teacher's choice is not the expert's (a few percent of all), the
    /// rest from every sample. A new run only (--resume keeps its own). [default: 0, every
    /// sample alike]
    #[arg(long)]
    pub deviations: Option<f64>,
    /// Imitation taught by the lookahead: each training (and validation) scenario also gives
    /// the decisions of an episode of POLICY (a policy file, typically an earlier run's, or
    /// a built-in name), labelled by the lookahead in the states POLICY reached (DAgger: the
    /// learner's own states, which the teacher's episodes never visit). About K + 2 expert
    /// episodes per decision, as the lookahead. A new run only (--resume keeps its own).
    #[arg(long, value_name = "POLICY")]
    pub follow: Option<String>,
    /// Training scenarios (seeds 0..N): every decision the teacher makes in each is a sample.
    #[arg(long, default_value_t = 200)]
    pub scenarios: usize,
    /// Validation scenarios for the curve (seeds from 500000).
    #[arg(long, default_value_t = 20)]
    pub validation: usize,
    /// Held-out scenarios for the final evaluation (seeds from 1000000); 0 skips it.
    #[arg(long, default_value_t = 100)]
    pub eval: usize,
    #[arg(long, default_value_t = 32)]
    pub batch: usize,
    /// Learning rate. Default: 1e-3 (imitation); PPO 1e-5 (incentive), 3e-5 (direct): at 1e-4
    /// PPO moved the BiG-CAM policy away from its imitation (held-out 63.9 -> 58.8 %).
    #[arg(long)]
    pub lr: Option<f64>,
    /// Seed of the initial weights and the batches (PPO: of the rollout draws and the
    /// minibatch order).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Embedding width h (papers: 128).
    #[arg(long, default_value_t = Hyper::PAPER.hidden)]
    pub hidden: usize,
    /// The MLP encoder's hidden width (--arch mlp; the CAPAM-TD paper's MLP-RL: 512)
    /// [default: h].
    #[arg(long)]
    pub mlp_width: Option<usize>,
    /// Encoder layers (papers: 2 to 3).
    #[arg(long, default_value_t = Hyper::PAPER.layers)]
    pub layers: usize,
    /// The task graph (a new imitation run only; --init and --resume keep theirs).
    #[command(flatten)]
    pub graph: mrta_policy::cli::TaskGraphArgs,
    /// A curve point (validation) every N steps.
    #[arg(long, default_value_t = 50)]
    pub log_every: u64,
    /// A checkpoint every N steps (and at the end).
    #[arg(long, default_value_t = 200)]
    pub checkpoint_every: u64,
    /// Also keep each periodic checkpoint as OUT.stepNNNNNN.ckpt (for `mrta analyze sinkhorn`).
    #[arg(long)]
    pub keep_checkpoints: bool,
    /// PPO: the imitation checkpoint to fine-tune (its configuration is kept), or a PPO
    /// checkpoint to continue as a new stage: the run keeps its weights, critic, optimiser
    /// moments, iteration count and curve and goes on with this command's PPO settings (their
    /// defaults where not given: --cells, --episodes, --lr, --entropy, ...); its rollouts are
    /// new scenarios, --iterations counts the run's iterations in all, and the model card
    /// lists the stages. Or a policy file (.onnx) this project wrote (a shipped file, a
    /// soup): a new run from its weights (its architecture, sizes and task graph; --preset,
    /// --seed from the command line) with a new critic and optimiser moments, which a file
    /// does not hold.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// PPO: iterations in all (a resumed run continues up to this many).
    #[arg(long, default_value_t = 20)]
    pub iterations: u64,
    /// PPO: rollout episodes per iteration (scenarios of seeds from 2000000).
    #[arg(long, default_value_t = 8)]
    pub episodes: usize,
    /// PPO, incentive: probability per decision of drawing the LogNormal weights.
    #[arg(long, default_value_t = 0.2)]
    pub epsilon: f64,
    /// PPO, incentive: draw only the deciding robot's row of weights (the peers' rows take the
    /// mean), instead of every fed edge.
    #[arg(long)]
    pub own_row: bool,
    /// PPO: passes over each iteration's decisions (minibatches of --batch).
    #[arg(long, default_value_t = 4)]
    pub epochs: usize,
    /// PPO: weight of the entropy bonus.
    #[arg(long, default_value_t = 0.01)]
    pub entropy: f64,
    /// PPO: the share of the reward credited per delivery, 0 to 1 (ours, not the papers'): each
    /// decision earns that share of its own trip's part of the completion rate (the units it
    /// delivered to tasks done in time, over their demand and the number of tasks), the rest
    /// is the episode's completion less the expert's; 0: the episode reward alone.
    #[arg(long, default_value_t = 0.0, value_parser = mrta_common::variant::parse_share)]
    pub credit: f64,
    /// PPO: weight of the scenarios the expert finds hard, K from 0 to 8 (ours, not the
    /// papers'): each episode's rewards are scaled by (m / E)^K, E the expert's completion on
    /// that scenario and m its mean over the iteration's episodes of the same world (--cells),
    /// so gains where the expert does poorly count more, aimed at a smaller spread between
    /// scenarios; 0: every episode alike.
    #[arg(long, default_value_t = 0.0, value_parser = parse_hard)]
    pub hard: f64,
    /// The worlds of the PPO rollouts or of the imitation scenarios, taken in turn
    /// ([PRESET:]TASKSxROBOTS, comma-separated, e.g. 50x6,100x24,capamtd:100x13; without a
    /// preset, the run's); the policy's crop stays the run's size (--tasks x --robots, or
    /// --init's). Default: the run's preset and size.
    #[arg(long, value_delimiter = ',')]
    pub cells: Vec<crate::ppo::RolloutCell>,
}

/// `mrta train`.
pub fn run(args: &TrainArgs, command: &str) -> anyhow::Result<Report> {
    anyhow::ensure!(
        args.out.extension().is_some_and(|e| e == "onnx"),
        "--out {}: the policy file must end in .onnx",
        args.out.display()
    );
    match args.method {
        Method::Imitation => crate::imitate::drive(args, command),
        Method::Ppo => {
            anyhow::ensure!(
                args.teacher.is_none() && args.deviations.is_none() && args.follow.is_none(),
                "--teacher, --deviations and --follow apply to imitation only (PPO learns from \
                 its rollouts' rewards)"
            );
            crate::ppo::drive(args, command)
        }
    }
}

/// `--hard`: a finite number from 0 to 8.
fn parse_hard(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(k) if (0.0..=8.0).contains(&k) => Ok(k),
        _ => Err(format!("{s:?}: expected a number from 0 to 8")),
    }
}
