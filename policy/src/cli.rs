//! `mrta policy ...`: the arguments, flattened into the `mrta` command as one subcommand.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use mrta_common::Scenario;

use crate::arch::expert::ExpertConstants;
use crate::arch::{Arch, ArchSpec, Hyper};
use crate::contract::Size;
use crate::tools::{self, WriteWhat};

/// Policy files: inspect, write, measure.
#[derive(Debug, Args)]
pub struct PolicyArgs {
    #[command(subcommand)]
    pub command: PolicyCommand,
}

#[derive(Debug, Subcommand)]
pub enum PolicyCommand {
    /// Show a policy file's metadata, inputs, outputs, parameter count and a test inference.
    Inspect {
        /// The `.onnx` file.
        file: PathBuf,
    },
    /// Write an architecture as an ONNX policy file.
    Write(Box<WriteArgs>),
    /// Measure decision times (medians, nothing asserted): of one file with --policy, split
    /// into features, inference and matching / argmax; else of the architectures at the
    /// papers' sizes.
    Bench(BenchArgs),
    /// Write a trained file's network again for other sizes (`dynamic`, or fixed T x R): the
    /// same weights, a larger crop or none; or under an architecture with the same parameters
    /// (`--arch capam-busy` for a CapAM file: the depot masked at home while a task is
    /// feasible). With the file's own sizes and architecture: the same network written again
    /// in this build's graph form (a file written before a faster form, docs/policy.md),
    /// checked to compute the source's outputs, with `mrta.rewritten_from`.
    Resize {
        /// The trained `.onnx` file (written by `mrta train`).
        file: PathBuf,
        /// Task rows: a number, or `dynamic` [default: the file's].
        #[arg(long, value_parser = parse_size)]
        tasks: Option<Size>,
        /// Robot rows: a number, or `dynamic` [default: the file's].
        #[arg(long, value_parser = parse_size)]
        robots: Option<Size>,
        /// The architecture to write the weights under; it must have the same parameters as
        /// the file's (capam and capam-busy) [default: the file's].
        #[arg(long, value_parser = parse_arch)]
        arch: Option<Arch>,
        #[arg(long)]
        out: PathBuf,
    },
    /// Write the element-wise weighted mean of the parameters of trained files of one
    /// network (the same architecture, hyperparameters, sizes and task graph), e.g. two
    /// checkpoints of one PPO run (weight averaging, a "model soup"). The card is the first
    /// file's, with `mrta.averaged_from` naming every file, its sha256 and its weight, and
    /// without the first file's held-out figures (measure the new file with `mrta eval`).
    Average {
        /// Two or more trained `.onnx` files (written by `mrta train`).
        #[arg(required = true, num_args = 2..)]
        files: Vec<PathBuf>,
        /// Each file's weight, comma-separated, in the files' order (positive; scaled to sum
        /// to 1) [default: equal].
        #[arg(long, value_delimiter = ',')]
        weights: Option<Vec<f64>>,
        #[arg(long)]
        out: PathBuf,
    },
}

/// `mrta policy bench`.
#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    /// Decisions measured per case (after each robot's first).
    #[arg(long, default_value_t = 30)]
    pub decisions: usize,
    /// The `.onnx` file to time, on a generated scenario of --preset, --tasks, --robots,
    /// --seed (bench/peers/policy_onnxruntime.py times the same file with onnxruntime).
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// With --policy: the scenario's preset.
    #[arg(long, default_value = "bigcam", requires = "policy")]
    pub preset: mrta_common::preset::Preset,
    /// With --policy: tasks.
    #[arg(long, default_value_t = 50, requires = "policy")]
    pub tasks: usize,
    /// With --policy: robots.
    #[arg(long, default_value_t = 6, requires = "policy")]
    pub robots: u32,
    /// With --policy: the scenario's seed.
    #[arg(long, default_value_t = 1, requires = "policy")]
    pub seed: u64,
    /// With --policy: also time each node of the plan (op by op; the timing itself adds a
    /// little to every node) and list where the inference's time goes.
    #[arg(long, requires = "policy")]
    pub ops: bool,
    /// With --policy: also run each decision's inference this many more times on the same
    /// inputs, back to back, and report their median as `inference, warm` (the peer's
    /// measurement: one input in a loop, caches warm); 0 runs none.
    #[arg(long, default_value_t = 0, requires = "policy")]
    pub repeat: usize,
}

/// An architecture by name, for `--arch` values.
pub fn parse_arch(s: &str) -> Result<Arch, String> {
    Arch::parse(s).ok_or_else(|| format!("unknown architecture {s:?}; known: {}", Arch::names()))
}

fn parse_size(s: &str) -> Result<Size, String> {
    if s == "dynamic" {
        return Ok(Size::Dynamic);
    }
    match s.parse::<usize>() {
        Ok(n) if n > 0 && n <= crate::contract::MAX_SIZE => Ok(Size::Fixed(n)),
        _ => Err(format!(
            "expected a positive integer or `dynamic`, got {s:?} (at most {})",
            crate::contract::MAX_SIZE
        )),
    }
}

/// `--task-graph`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TaskGraphKind {
    Feature,
    Topological,
}

/// The task graph a network reads (`mrta policy write`, `mrta train`).
#[derive(Debug, Clone, Args)]
pub struct TaskGraphArgs {
    /// The task graph the network reads: `feature` (1 / (1 + |f_i - f_j|)), or `topological`
    /// (CAPAM-TD: persistence diagrams of each task's neighbourhood; docs/policy-contract.md).
    #[arg(long, value_enum, default_value_t = TaskGraphKind::Feature)]
    pub task_graph: TaskGraphKind,
    /// Topological task graph: the neighbour radius (`mrta.td.radius`).
    #[arg(long, default_value_t = mrta_common::topology::DEFAULT_RADIUS)]
    pub td_radius: f64,
    /// Topological task graph: the hops of a neighbourhood (`mrta.td.hops`).
    #[arg(long, default_value_t = mrta_common::topology::DEFAULT_HOPS)]
    pub td_hops: u32,
}

impl Default for TaskGraphArgs {
    fn default() -> Self {
        TaskGraphArgs {
            task_graph: TaskGraphKind::Feature,
            td_radius: mrta_common::topology::DEFAULT_RADIUS,
            td_hops: mrta_common::topology::DEFAULT_HOPS,
        }
    }
}

impl TaskGraphArgs {
    /// The task graph these flags say, its parameters checked.
    pub fn task_graph(&self) -> anyhow::Result<crate::contract::TaskGraph> {
        Ok(match self.task_graph {
            TaskGraphKind::Feature => crate::contract::TaskGraph::Feature,
            TaskGraphKind::Topological => crate::contract::TaskGraph::Topological(
                mrta_common::topology::TdParams::new(self.td_radius, self.td_hops)
                    .map_err(|e| anyhow::anyhow!("--td-radius/--td-hops: {e}"))?,
            ),
        })
    }
}

#[derive(Debug, Args)]
pub struct WriteArgs {
    /// `bigcam` (incentive), `bigcam-residual` or `bigcam-residual-centred` (residual:
    /// untrained, the expert; centred: each row's log factor has mean 0), `capam`,
    /// `capam-busy` (CapAM with the depot masked at home while a fed task is feasible) or
    /// `mlp` (direct): random weights from --seed, to be trained; `expert-incentive`: the
    /// SPEC 4.1 rule as a graph (needs --scenario or --max-range, --speed and --alpha).
    #[arg(long)]
    pub arch: String,
    /// Task rows the model is built for: a number, or `dynamic`.
    #[arg(long, value_parser = parse_size, default_value = "dynamic")]
    pub tasks: Size,
    /// Robot rows the model is built for: a number, or `dynamic`.
    #[arg(long, value_parser = parse_size, default_value = "dynamic")]
    pub robots: Size,
    /// Seed of the random initial weights.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// h: embedding width [default: 128].
    #[arg(long)]
    pub hidden: Option<usize>,
    /// The MLP encoder's hidden width (--arch mlp; the CAPAM-TD paper's MLP-RL: 512)
    /// [default: h].
    #[arg(long)]
    pub mlp_width: Option<usize>,
    /// K: order of the graph filters [default: 3].
    #[arg(long)]
    pub k: Option<usize>,
    /// P: number of moments [default: 3].
    #[arg(long)]
    pub p: Option<usize>,
    /// Encoder layers [default: 2].
    #[arg(long)]
    pub layers: Option<usize>,
    /// Attention heads [default: 8].
    #[arg(long)]
    pub heads: Option<usize>,
    #[command(flatten)]
    pub graph: TaskGraphArgs,
    /// expert-incentive: take max_range, speed and alpha from this scenario file.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// expert-incentive: max_range (km).
    #[arg(long)]
    pub max_range: Option<f64>,
    /// expert-incentive: speed (km/s).
    #[arg(long)]
    pub speed: Option<f64>,
    /// expert-incentive: alpha, the latest deadline (s).
    #[arg(long)]
    pub alpha: Option<f64>,
    /// Output file.
    #[arg(long)]
    pub out: PathBuf,
}

impl WriteArgs {
    /// What to write, checked.
    pub fn what(&self) -> anyhow::Result<WriteWhat> {
        if self.arch == "expert-incentive" {
            let constants = match &self.scenario {
                Some(path) => {
                    let text = mrta_common::files::read_bounded_string(
                        path,
                        mrta_common::files::SCENARIO_FILE_MAX,
                        "--scenario",
                    )?;
                    let s = Scenario::from_json(&text)
                        .map_err(|e| anyhow::anyhow!("--scenario {}: {e}", path.display()))?;
                    ExpertConstants::of(&mrta_common::env::Env::new(&s))
                }
                None => match (self.max_range, self.speed, self.alpha) {
                    (Some(max_range), Some(speed), Some(alpha))
                        if [max_range, speed, alpha]
                            .iter()
                            .all(|v| v.is_finite() && *v > 0.0) =>
                    {
                        ExpertConstants {
                            max_range,
                            speed,
                            alpha,
                        }
                    }
                    _ => anyhow::bail!(
                        "--arch expert-incentive needs --scenario FILE, or all of --max-range, \
                         --speed and --alpha (each > 0)"
                    ),
                },
            };
            return Ok(WriteWhat::Expert {
                constants,
                tasks: self.tasks,
                robots: self.robots,
            });
        }
        let Some(arch) = Arch::parse(&self.arch) else {
            anyhow::bail!(
                "--arch: unknown architecture {:?}; expected {} or expert-incentive",
                self.arch,
                Arch::names()
            );
        };
        let d = Hyper::PAPER;
        let hyper = Hyper {
            hidden: self.hidden.unwrap_or(d.hidden),
            k: self.k.unwrap_or(d.k),
            p: self.p.unwrap_or(d.p),
            layers: self.layers.unwrap_or(d.layers),
            heads: self.heads.unwrap_or(d.heads),
            clip: d.clip,
            mlp_width: self.mlp_width,
        };
        hyper.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(WriteWhat::Arch(ArchSpec {
            arch,
            hyper,
            tasks: self.tasks,
            robots: self.robots,
            task_graph: self.graph.task_graph()?,
            seed: self.seed,
        }))
    }
}

/// Runs `mrta policy ...`, printing to standard output.
pub fn run(args: &PolicyArgs) -> anyhow::Result<()> {
    let text = match &args.command {
        PolicyCommand::Inspect { file } => tools::inspect(file)?,
        PolicyCommand::Write(w) => tools::write(&w.what()?, &w.out)? + "\n",
        PolicyCommand::Resize {
            file,
            tasks,
            robots,
            arch,
            out,
        } => tools::resize(file, *tasks, *robots, *arch, out)? + "\n",
        PolicyCommand::Average {
            files,
            weights,
            out,
        } => tools::average(files, weights.as_deref(), out)? + "\n",
        PolicyCommand::Bench(b) => match &b.policy {
            Some(file) => tools::bench_file(file, b)?,
            None => tools::bench(b.decisions)?,
        },
    };
    print!("{text}");
    Ok(())
}
