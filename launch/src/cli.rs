//! Command-line arguments.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};
use mrta_common::preset::Preset;
use mrta_common::scenario::{MAX_RANGE, MAX_ROBOTS, MAX_TASKS};
use mrta_common::variant::{Fleet, Variant};

/// Decentralized multi-robot task allocation for collective transport (MRTA-CT).
///
/// With no command, runs the built-in default scenario (bigcam preset, 50 tasks, 6 robots,
/// seed 0) with the expert policy on the swarm engine and prints its summary.
#[derive(Debug, Parser)]
#[command(name = "mrta", version, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Write a scenario file drawn from a preset (docs/spec.md section 1).
    Generate(GenerateArgs),
    /// Run one episode and write its result file (docs/spec.md section 5).
    Run(RunArgs),
    /// The offline optimum of a small scenario: the plan that completes the most tasks,
    /// proven optimal or the best found with an upper bound (our exact search, started from
    /// the expert's episode; docs/exact.md).
    Solve(SolveArgs),
    /// Write an episode viewer: one self-contained HTML file (data and code inline, loads
    /// nothing) that replays a result on its scenario: robots moving along their legs, tasks
    /// served or missed, comm links, a timeline (docs/view.md).
    View(crate::view::ViewArgs),
    /// Write a new run key (for `world-sim` and `robot-node --key-file` across hosts): 32
    /// random bytes as 64 hexadecimal digits, readable by the owner only.
    Key(KeyArgs),
    /// Write the robots' copy of a scenario (for `robot-node --scenario` across hosts): the
    /// tasks released online (`release` > 0) are withheld, and the world announces each at its
    /// release. A scenario without online tasks is copied as it is.
    RobotsCopy(RobotsCopyArgs),
    /// A plain zenoh router for runs across hosts (one per host, robots connect to their own):
    /// it forwards the run's messages and liveliness, holds no state of the run, and runs
    /// until it is killed or, with --lifeline, until its standard input closes.
    Router(RouterArgs),
    /// Measure decision, matching and episode times (medians; nothing is asserted).
    Bench(BenchArgs),
    /// One robot of a swarm run (started by `mrta run --engine swarm`).
    #[command(hide = true)]
    RobotNode(mrta_swarm::args::RobotArgs),
    /// The world of a swarm run (started by `mrta run --engine swarm`).
    #[command(hide = true)]
    WorldSim(mrta_swarm::args::WorldArgs),
    /// ONNX policy files: inspect, write an architecture, measure inference.
    Policy(mrta_policy::cli::PolicyArgs),
    /// Train a policy (imitation of the expert, or PPO fine-tuning of an imitation checkpoint)
    /// and write it as an ONNX policy file, with checkpoints, a training curve (CSV, SVG) and a
    /// held-out evaluation.
    Train(mrta_train::cli::TrainArgs),
    /// Analyses of trained policies.
    #[command(subcommand)]
    Analyze(Analyze),
    /// Compare methods across problem sizes: every method on the same scenarios of each cell,
    /// one row per episode (results.csv), statistics with paired and Welch t-tests
    /// (summary.json), a report (Markdown, HTML) and box plots (SVG).
    Eval(crate::eval::EvalArgs),
}

#[derive(Debug, Subcommand)]
pub enum Analyze {
    /// Mean Sinkhorn distance between an incentive policy's weights and the expert's, over a
    /// fixed set of states, for a series of checkpoints (the BiG-CAM paper's Fig. 6); CSV + SVG.
    Sinkhorn(mrta_train::analyze::SinkhornArgs),
    /// CAPAM-TD's topological task graph of a scenario (every task, as at t = 0): each task's
    /// persistence diagram and the N x N task_graph, as JSON (`mrta-td/1`) for other tools to
    /// check (docs/policy-contract.md, "The topological task graph").
    Topology(crate::topology::TopologyArgs),
}

fn parse_preset(s: &str) -> Result<Preset, String> {
    s.parse()
}

/// `--tasks`: 0 to [`MAX_TASKS`], the bound of a scenario.
fn parse_tasks(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if n <= MAX_TASKS => Ok(n),
        Ok(n) => Err(format!("at most {MAX_TASKS} tasks, got {n}")),
        Err(e) => Err(format!("expected a number of tasks, got {s:?}: {e}")),
    }
}

/// Where the scenario comes from: a preset draw.
#[derive(Debug, Clone, Args)]
pub struct PresetArgs {
    /// Scenario preset: `bigcam` (BiG-CAM paper) or `capamtd` (CAPAM-TD paper).
    #[arg(long, value_parser = parse_preset, default_value = "bigcam")]
    pub preset: Preset,
    /// Number of tasks, at most 100000 [default: the preset's, 50].
    #[arg(long, value_parser = parse_tasks)]
    pub tasks: Option<usize>,
    /// Number of robots, 1 to 10000 [default: the --fleet mix's, else the preset's, 6].
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=i64::from(MAX_ROBOTS)))]
    pub robots: Option<u32>,
    #[command(flatten)]
    pub variant: VariantArgs,
}

/// The variants of a preset draw (docs/spec.md 7.1, 7.2).
#[derive(Debug, Clone, Default, Args)]
pub struct VariantArgs {
    /// Release this share of the tasks online (docs/spec.md 7.2), 0 to 1: round(SHARE x N)
    /// tasks chosen at random, each released at its deadline x U[0, 0.5), drawn from the seed.
    #[arg(long, value_name = "SHARE", value_parser = parse_share)]
    pub online: Option<f64>,
    /// A mixed fleet (docs/spec.md 7.1): groups `COUNT[:KEY=VALUE,...]` separated by `;`, in
    /// robot order, keys `speed` (km/s), `max_range` (km), `capacity`; a value not given is
    /// the preset's. E.g. "4:speed=0.01,capacity=6;2:speed=0.02,capacity=3". The counts sum
    /// to --robots, or give it.
    #[arg(long, value_name = "MIX", value_parser = parse_fleet)]
    pub fleet: Option<Fleet>,
}

impl VariantArgs {
    pub fn variant(&self) -> Variant {
        Variant {
            online: self.online,
            fleet: self.fleet.clone(),
        }
    }
}

pub fn parse_share(s: &str) -> Result<f64, String> {
    mrta_common::variant::parse_share(s)
}

pub fn parse_fleet(s: &str) -> Result<Fleet, String> {
    s.parse()
}

impl Default for PresetArgs {
    fn default() -> Self {
        PresetArgs {
            preset: Preset::Bigcam,
            tasks: None,
            robots: None,
            variant: VariantArgs::default(),
        }
    }
}

impl PresetArgs {
    /// The preset's draw of `seed`, with the variant applied.
    pub fn generate(&self, seed: u64) -> anyhow::Result<mrta_common::Scenario> {
        let p = self.preset.params();
        let variant = self.variant.variant();
        let robots = variant
            .robots(self.robots, p.robots)
            .map_err(anyhow::Error::msg)?;
        let mut s = self
            .preset
            .generate(self.tasks.unwrap_or(p.tasks), robots, seed);
        variant.apply(&mut s, seed).map_err(anyhow::Error::msg)?;
        s.validate()?;
        Ok(s)
    }
}

/// `--time-limit`: seconds, finite, > 0 and at most a week.
pub fn parse_time_limit(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 604_800.0 => Ok(v),
        _ => Err(format!(
            "expected seconds, a number above 0 and at most 604800, got {s:?}"
        )),
    }
}

#[derive(Debug, Args)]
#[command(after_help = "\
The plan file (JSON, \"format\": \"mrta-ct-plan/1\"): tasks_done, optimal, bound, seconds and \
routes, one list of stops {node, arrive, deliver} per robot, node 0 the depot. tasks_done is \
what replaying the plan under the world rules gives, and never less than the expert's episode \
(run seed --seed). optimal is true when the search proved that no plan completes more tasks; \
otherwise bound is an upper bound (the energy bound). Communication limits are ignored: the \
plan is centralised, with full information. For alike robots and tasks known from the start \
(no SPEC 7 fleets, releases or failures). Method, sizes and limits: docs/exact.md.")]
pub struct SolveArgs {
    /// Scenario file (JSON, docs/spec.md section 1).
    #[arg(long)]
    pub scenario: PathBuf,
    /// Wall-clock limit of the whole solve, seconds; at the limit the best plan found is
    /// written with the bound.
    #[arg(long, value_parser = parse_time_limit, default_value = "60")]
    pub time_limit: f64,
    /// Run seed of the expert episode the search starts from.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Plan file to write (whole or not at all) [default: standard output].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print no summary.
    #[arg(long, short)]
    pub quiet: bool,
}

#[derive(Debug, Args)]
pub struct KeyArgs {
    /// The key file to write (refused if it exists).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Debug, Args)]
pub struct RouterArgs {
    #[command(flatten)]
    pub zenoh: mrta_swarm::net::ZenohArgs,
    /// The largest message it forwards, bytes (at least the run's limit: docs/swarm.md).
    #[arg(long, value_name = "BYTES", default_value_t = 16 << 20)]
    pub max_message_size: usize,
    /// Exit when standard input closes.
    #[arg(long)]
    pub lifeline: bool,
}

#[derive(Debug, Args)]
pub struct RobotsCopyArgs {
    /// The full scenario (the one the world-sim reads).
    #[arg(long)]
    pub scenario: PathBuf,
    /// The robots' copy to write.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Debug, Args)]
pub struct GenerateArgs {
    #[command(flatten)]
    pub preset: PresetArgs,
    /// Seed of the scenario draw; one seed, one file, byte for byte.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output file [default: standard output].
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Which engine runs the episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Default)]
pub enum Engine {
    /// One process: the world and every robot's logic, in event order (the reference).
    Local,
    /// A world-sim process and one robot-node process per robot, over zenoh.
    #[default]
    Swarm,
}

impl Engine {
    pub fn name(self) -> &'static str {
        match self {
            Engine::Local => "local",
            Engine::Swarm => "swarm",
        }
    }
}

/// A communication range override: kilometres, or `none` for unlimited.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommRange(pub Option<f64>);

fn parse_comm_range(s: &str) -> Result<CommRange, String> {
    if s.eq_ignore_ascii_case("none") {
        return Ok(CommRange(None));
    }
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && (0.0..=MAX_RANGE).contains(&v) => Ok(CommRange(Some(v))),
        _ => Err(format!(
            "expected a range in km (a number from 0 to {MAX_RANGE:e}) or `none`, got {s:?}"
        )),
    }
}

#[derive(Debug, Args)]
pub struct RunArgs {
    /// Scenario file (JSON, docs/spec.md section 1). Without it, the scenario is drawn from --preset.
    #[arg(long, conflicts_with_all = ["preset", "tasks", "robots", "online", "fleet"])]
    pub scenario: Option<PathBuf>,
    #[command(flatten)]
    pub preset: PresetArgs,
    /// Seed of the run: draws the preset scenario (without --scenario) and seeds every robot's
    /// own generator (Feas-Rnd, sampling).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Policy: `expert` (BiG-MRTA), `feas-rnd` (random feasible task), an ONNX policy file
    /// (`FILE.onnx`, see docs/policy-contract.md), or a per-robot config (`FILE.json`, see docs/policy.md).
    /// `lookahead[:K]` is the one-step lookahead over the expert (centralised, --engine local
    /// only; docs/training.md), `lookahead-busy[:K]` the same without waits at home where the
    /// expert takes a task.
    #[arg(long, default_value = "expert")]
    pub policy: String,
    #[command(flatten)]
    pub sampling: mrta_swarm::args::SamplingFlags,
    /// Engine that runs the episode.
    #[arg(long, value_enum, default_value_t = Engine::Swarm)]
    pub engine: Engine,
    /// Override the scenario's communication range: km, or `none` for unlimited.
    #[arg(long, value_parser = parse_comm_range)]
    pub comm_range: Option<CommRange>,
    /// Result file (JSON, docs/spec.md section 5). Written whole or not at all.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also write the episode viewer of this run (HTML, as `mrta view` writes it).
    #[arg(long, value_name = "FILE.html")]
    pub view: Option<PathBuf>,
    /// Print no summary.
    #[arg(long, short)]
    pub quiet: bool,
    /// Swarm: zenoh configuration file (JSON5) for every child process, the base of each
    /// session's config (see docs/swarm.md); the mode (router for world-sim, client for the
    /// robots) applies unless the file sets one.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Swarm: an extra endpoint for the world-sim's router to listen on (repeatable), besides
    /// the loopback one its robots use, e.g. `tcp/0.0.0.0:7447`.
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Swarm: an endpoint for the world-sim's router to connect to (repeatable), e.g. another
    /// zenoh router.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Swarm: the largest message in bytes any process sends or accepts [default: twice the
    /// largest knowledge reply the scenario allows, at least 1 MiB; docs/swarm.md].
    #[arg(long, value_name = "BYTES", value_parser = mrta_swarm::args::parse_message_size)]
    pub max_message_size: Option<usize>,
    /// Swarm: seconds of silence after which a robot (hung, stopped, cut off) is declared
    /// failed, zenoh's link lease [default: 2].
    #[arg(long, value_name = "SECONDS")]
    pub lease: Option<f64>,
    /// Swarm: start the robots from this robot-node binary of the same build (the workspace's
    /// `robot-node`, `target/release/robot-node` after `cargo build --release`) instead of
    /// `mrta robot-node`: a smaller program, so a smaller resident set per robot
    /// [default: this program].
    #[arg(long, value_name = "PATH")]
    pub robot_program: Option<PathBuf>,
}

impl RunArgs {
    /// The zenoh flags, as the shared struct the swarm's processes take.
    pub fn zenoh(&self) -> mrta_swarm::net::ZenohArgs {
        mrta_swarm::net::ZenohArgs {
            connect: self.connect.clone(),
            listen: self.listen.clone(),
            zenoh_config: self.zenoh_config.clone(),
            lease: self.lease,
        }
    }
}

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// What to measure.
    #[arg(value_enum, default_value_t = BenchWhat::All)]
    pub what: BenchWhat,
    /// Repetitions per measurement (the median is reported).
    #[arg(long, default_value_t = 31)]
    pub reps: usize,
    /// Comma-separated sizes as TASKSxROBOTS.
    #[arg(long, default_value = "50x6,100x12,250x30,500x60,500x120")]
    pub sizes: String,
    /// The policy of `mrta bench swarm` (as `mrta run --policy`).
    #[arg(long, default_value = "expert")]
    pub policy: String,
    /// With `decision`: also time the numpy + scipy peer (bench/peers/decision_numpy.py, run
    /// with python3; it needs numpy and scipy) on the same scenarios, from the start of the
    /// episode.
    #[arg(long)]
    pub peer: bool,
    /// With `swarm`: the robots' program, as `mrta run --robot-program`.
    #[arg(long, value_name = "PATH")]
    pub robot_program: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BenchWhat {
    /// Everything below.
    All,
    /// One expert decision (knowledge -> incentive -> matching -> action) from mid-episode states.
    Decision,
    /// Whole local episodes.
    Episode,
    /// The sparse matching solver against the `lsap` crate on random bigraphs.
    Matching,
    /// Sealing and opening a swarm message (HMAC tag) next to encoding and parsing it alone.
    Wire,
    /// Swarm episodes (processes over zenoh) next to the local engine, both presets.
    Swarm,
    /// CAPAM-TD's topological task graph (persistence diagrams, Wasserstein distances) of
    /// capamtd scenarios, per task count of --sizes.
    Topology,
}
