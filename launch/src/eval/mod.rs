//! `mrta eval`: the papers' experiments in one command. Every method runs on the same
//! scenarios of each cell (paired), with the same run seed per scenario; one row per episode
//! in results.csv, then summary.json (`mrta-eval/1`), report.md, report.html and
//! boxplots.svg. Only [`episode`] calls into the engines.
//!
//! Order of work: everything is parsed, loaded and checked (cells, methods, scenario files, an
//! existing results.csv) before the first episode; episodes run sample by sample (sample 0 of
//! every cell and method, then sample 1, ...), so an interrupted run holds the same number of
//! samples in every cell; the final results.csv is rewritten in plan order (cell, scenario,
//! method).

mod episode;
pub mod grid;
mod report;
mod rows;
pub mod stats;
mod summary;
mod svg;

use std::collections::BTreeMap;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::Instant;

use anyhow::{bail, Context};
use clap::Args;
use mrta_common::files::{read_scenario, write_atomic};
use mrta_common::preset::Preset;
use mrta_common::variant::Variant;
use mrta_common::Scenario;

use crate::cli::Engine;
use episode::{Failure, Method};
use grid::{Cell, Grid};
use rows::Row;

pub use rows::COLUMNS;

fn parse_preset(s: &str) -> Result<Preset, String> {
    s.parse()
}

/// The value of `--cells` (a newtype: clap would read a bare `Vec` as a repeated flag).
#[derive(Clone, Debug)]
pub struct Cells(pub Vec<Cell>);

fn parse_cells(s: &str) -> Result<Cells, String> {
    Cell::parse_list(s).map(Cells)
}

/// The seed ranges, shown at the end of `mrta eval --help`.
const SEEDS_HELP: &str = "\
Seeds: sample i of every cell has seed 10000000 + S * 1000000 + i (S = --seed, i < 1000000). \
The scenario is the preset's draw from that seed (with --online and --fleet applied), so `mrta \
run --preset P --tasks N --robots M --seed SEED --engine local` (with the same --online and \
--fleet) runs the same episode, and every method runs it with that run seed \
(paired). Training uses seeds below 3000000 (imitation 0.., validation 500000.., held-out \
1000000.., PPO rollouts 2000000..), so no evaluation scenario was seen in training. With \
--scenarios, the files of a cell, in name order, get run seeds 10000000 + S * 1000000 + i. \
See docs/eval/README.md.";

/// `mrta eval` (issue 10).
#[derive(Debug, Args)]
#[command(
    group(clap::ArgGroup::new("source").required(true).args(["grid", "cells", "scenarios"])),
    after_help = SEEDS_HELP
)]
pub struct EvalArgs {
    /// A paper's grid: `bigcam` (the BiG-CAM paper's Table I: 50x6, 50x12, 100x12, 100x24,
    /// 250x30, 250x60, 500x60, 500x120; bigcam preset) or `capamtd` (the CAPAM-TD paper's 15
    /// cells, 25x2 to 500x121; capamtd preset).
    #[arg(long, value_enum)]
    pub grid: Option<Grid>,
    /// Cells as TASKSxROBOTS, comma-separated (e.g. 50x6,100x12), drawn from --preset.
    #[arg(long, value_parser = parse_cells)]
    pub cells: Option<Cells>,
    /// Every scenario file (*.json) in this folder: a file's cell is its TASKSxROBOTS, its
    /// scenario id the file name without `.json`.
    #[arg(long, value_name = "DIR")]
    pub scenarios: Option<PathBuf>,
    /// Comma-separated methods: anything `mrta run --policy` takes (expert, feas-rnd,
    /// FILE.onnx, CONFIG.json), optionally named `NAME=SPEC`; the label is NAME, else the
    /// policy's name (the file stem for files). Tests compare every pair. `exact` is the
    /// offline optimum of `mrta solve` (see --exact-time-limit): it runs in the cells of at
    /// most 25 tasks only, and adds the optimality gap of every method to the report.
    /// `lookahead[:K]` is the one-step lookahead over the expert (centralised, on the local
    /// engine whatever --engine: each decision forks the whole system per candidate action,
    /// K candidate tasks, default 8, 0 all, and runs the expert to the end; docs/training.md);
    /// `lookahead-busy[:K]` the same without waits at home where the expert takes a task.
    #[arg(long, default_value = "expert,feas-rnd")]
    pub methods: String,
    /// Time limit of method `exact` per scenario, seconds (one thread per solve; --jobs
    /// solves run at once).
    #[arg(long, value_parser = crate::cli::parse_time_limit, default_value = "60")]
    pub exact_time_limit: f64,
    /// Scenarios per cell (both papers: 100). A later run with more samples and --resume
    /// keeps the rows it has: sample i's seed does not depend on --samples.
    #[arg(long, default_value_t = 100, conflicts_with = "scenarios")]
    pub samples: u64,
    /// Selects the block of scenario seeds (see "Seeds" below); 0 to 1000000.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Scenario preset of --grid or --cells [default: the grid's; bigcam for --cells].
    #[arg(long, value_parser = parse_preset, conflicts_with = "scenarios")]
    pub preset: Option<Preset>,
    /// Release this share of each drawn scenario's tasks online (docs/spec.md 7.2), as `mrta
    /// generate --online` does.
    #[arg(long, value_name = "SHARE", value_parser = crate::cli::parse_share, conflicts_with = "scenarios")]
    pub online: Option<f64>,
    /// A mixed fleet for every drawn scenario (docs/spec.md 7.1), as `mrta generate --fleet`:
    /// its counts must sum to every cell's robots.
    #[arg(long, value_name = "MIX", value_parser = crate::cli::parse_fleet, conflicts_with = "scenarios")]
    pub fleet: Option<mrta_common::variant::Fleet>,
    /// Engine of every episode: `local` (one process) or `swarm` (a world-sim and a process
    /// per robot, over zenoh, per episode).
    #[arg(long, value_enum, default_value_t = Engine::Local)]
    pub engine: Engine,
    /// Episodes in parallel [default: the number of cores; 1 with --engine swarm, where each
    /// episode is a whole swarm].
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Output folder: results.csv (a row per episode; the last column, `error`, is empty
    /// unless the episode failed), methods.json (each method's policy files by sha256),
    /// summary.json (`mrta-eval/1`), report.md, report.html, boxplots.svg.
    #[arg(long, default_value = "eval")]
    pub out: PathBuf,
    /// Keep the finished rows of an existing results.csv in --out and run only the rest
    /// (rows with an error are run again). Give the same source, methods and seed; a method
    /// whose policy files differ (by sha256) from the ones in methods.json is refused.
    #[arg(long)]
    pub resume: bool,
    /// No progress line and no closing summary.
    #[arg(long, short)]
    pub quiet: bool,
    /// Failure drill for tests: every episode of this scenario id fails (local: at once;
    /// swarm: the world-sim is killed after the first event).
    #[arg(long, hide = true, value_name = "SCENARIO")]
    pub drill_fail: Option<String>,
}

/// One scenario of a cell.
struct Sample {
    id: String,
    seed: u64,
    scenario: Scenario,
}

struct CellPlan {
    name: String,
    tasks: usize,
    robots: u32,
    samples: Vec<Sample>,
}

/// Everything an evaluation runs, checked.
struct Plan {
    source: String,
    preset: Option<Preset>,
    cells: Vec<CellPlan>,
    methods: Vec<Method>,
}

/// An episode: indices into the plan.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
struct Job {
    cell: usize,
    sample: usize,
    method: usize,
}

impl Plan {
    fn jobs(&self) -> Vec<Job> {
        let mut jobs = Vec::new();
        for (c, cell) in self.cells.iter().enumerate() {
            for s in 0..cell.samples.len() {
                for m in 0..self.methods.len() {
                    if self.methods[m].is_exact() && cell.tasks > episode::EXACT_MAX_TASKS {
                        continue;
                    }
                    jobs.push(Job {
                        cell: c,
                        sample: s,
                        method: m,
                    });
                }
            }
        }
        jobs
    }

    fn key(&self, j: Job) -> (String, String, String) {
        (
            self.cells[j.cell].name.clone(),
            self.cells[j.cell].samples[j.sample].id.clone(),
            self.methods[j.method].label.clone(),
        )
    }
}

/// Splits `--methods` into (label, policy) pairs; refuses an empty, repeated or unsafe label.
fn method_labels(text: &str) -> anyhow::Result<Vec<(String, String)>> {
    let mut out: Vec<(String, String)> = Vec::new();
    for part in text.split(',') {
        let part = part.trim();
        if part.is_empty() {
            bail!("--methods {text:?}: an empty method");
        }
        let (label, policy) = match part.split_once('=') {
            Some((n, p)) => (n.trim().to_string(), p.trim().to_string()),
            None => {
                let p = Path::new(part);
                let label = if part.ends_with(".onnx") || part.ends_with(".json") {
                    p.file_stem()
                        .map(|s| s.to_string_lossy().into_owned())
                        .unwrap_or_default()
                } else {
                    part.to_string()
                };
                (label, part.to_string())
            }
        };
        if label.is_empty() || label.contains(['"', '\n', '\r']) {
            bail!("--methods: method {part:?} has no usable label (name it: NAME=SPEC)");
        }
        if policy.is_empty() {
            bail!("--methods: method {label:?} has no policy");
        }
        if out.iter().any(|(l, _)| *l == label) {
            bail!("--methods: the label {label:?} is given twice (name them: NAME=SPEC)");
        }
        out.push((label, policy));
    }
    Ok(out)
}

fn plan(args: &EvalArgs) -> anyhow::Result<Plan> {
    if args.seed > grid::MAX_SEED {
        bail!("--seed {} is above {}", args.seed, grid::MAX_SEED);
    }
    if args.samples == 0 || args.samples > grid::SEED_STRIDE {
        bail!(
            "--samples {} must be in 1..={}",
            args.samples,
            grid::SEED_STRIDE
        );
    }
    let mut methods = Vec::new();
    for (label, policy) in method_labels(&args.methods)? {
        let m = Method::load(&label, &policy)
            .with_context(|| format!("--methods: method {label} ({policy})"))?;
        methods.push(m);
    }
    let variant = Variant {
        online: args.online,
        fleet: args.fleet.clone(),
    };
    let with_variant = |source: String| match variant.label() {
        label if label.is_empty() => source,
        label => format!("{source}, {label}"),
    };
    let (source, preset, cells) = match (&args.grid, &args.cells, &args.scenarios) {
        (Some(g), _, _) => {
            let preset = args.preset.unwrap_or(g.preset());
            (
                with_variant(format!("grid {}", g.name())),
                Some(preset),
                draw(args, &variant, preset, &g.cells())?,
            )
        }
        (_, Some(Cells(cells)), _) => {
            let preset = args.preset.unwrap_or(Preset::Bigcam);
            let names: Vec<String> = cells.iter().map(|c| c.to_string()).collect();
            (
                with_variant(format!("cells {}", names.join(","))),
                Some(preset),
                draw(args, &variant, preset, cells)?,
            )
        }
        (_, _, Some(dir)) => (
            format!("scenarios {}", dir.display()),
            None,
            read_dir(dir, args.seed)?,
        ),
        _ => bail!("give one of --grid, --cells, --scenarios"),
    };
    for cell in &cells {
        for m in &methods {
            m.check_robots(cell.robots)
                .with_context(|| format!("--methods: method {} in cell {}", m.label, cell.name))?;
        }
    }
    Ok(Plan {
        source,
        preset,
        cells,
        methods,
    })
}

/// The preset's draws of every cell, with the variant (`--online`, `--fleet`) applied.
fn draw(
    args: &EvalArgs,
    variant: &Variant,
    preset: Preset,
    cells: &[Cell],
) -> anyhow::Result<Vec<CellPlan>> {
    let mut plans = Vec::new();
    for c in cells {
        let robots = variant
            .robots(Some(c.robots), c.robots)
            .map_err(|e| anyhow::anyhow!("cell {c}: {e}"))?;
        let mut samples = Vec::new();
        for i in 0..args.samples {
            let seed = grid::sample_seed(args.seed, i);
            let mut scenario = preset.generate(c.tasks, robots, seed);
            variant
                .apply(&mut scenario, seed)
                .map_err(|e| anyhow::anyhow!("cell {c}: {e}"))?;
            samples.push(Sample {
                id: seed.to_string(),
                seed,
                scenario,
            });
        }
        plans.push(CellPlan {
            name: c.to_string(),
            tasks: c.tasks,
            robots,
            samples,
        });
    }
    Ok(plans)
}

fn read_dir(dir: &Path, seed: u64) -> anyhow::Result<Vec<CellPlan>> {
    let entries = std::fs::read_dir(dir)
        .with_context(|| format!("--scenarios: cannot read the folder {}", dir.display()))?;
    let mut files = Vec::new();
    for e in entries {
        let path = e
            .with_context(|| format!("--scenarios: cannot read the folder {}", dir.display()))?
            .path();
        if path.is_file() && path.extension().is_some_and(|x| x == "json") {
            files.push(path);
        }
    }
    files.sort();
    if files.is_empty() {
        bail!(
            "--scenarios: no scenario file (*.json) in {}",
            dir.display()
        );
    }
    let mut by_cell: BTreeMap<Cell, Vec<(String, Scenario)>> = BTreeMap::new();
    for path in files {
        let scenario = read_scenario(&path).context("--scenarios")?;
        let id = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        if id.contains(['"', '\n', '\r']) {
            bail!(
                "--scenarios: the file name {} cannot be a scenario id",
                path.display()
            );
        }
        let cell = Cell {
            tasks: scenario.tasks.len(),
            robots: scenario.robots.count,
        };
        by_cell.entry(cell).or_default().push((id, scenario));
    }
    Ok(by_cell
        .into_iter()
        .map(|(cell, list)| CellPlan {
            name: cell.to_string(),
            tasks: cell.tasks,
            robots: cell.robots,
            samples: list
                .into_iter()
                .enumerate()
                .map(|(i, (id, scenario))| Sample {
                    id,
                    seed: grid::sample_seed(seed, i as u64),
                    scenario,
                })
                .collect(),
        })
        .collect())
}

/// The rows of an existing results.csv that this plan keeps (finished, in the plan), by job.
fn resumed(plan: &Plan, csv: &Path) -> anyhow::Result<BTreeMap<Job, Row>> {
    let mut kept = BTreeMap::new();
    if !csv.exists() {
        return Ok(kept);
    }
    let text = std::fs::read_to_string(csv)
        .with_context(|| format!("--resume: cannot read {}", csv.display()))?;
    let existing = rows::read(&text)
        .map_err(|e| anyhow::anyhow!("--resume: {} is not a results file: {e}", csv.display()))?;
    let index: BTreeMap<(String, String, String), Job> =
        plan.jobs().into_iter().map(|j| (plan.key(j), j)).collect();
    if existing.partial_last_line {
        eprintln!(
            "--resume: {} ends in a cut-off row (a killed run); it is dropped and run again",
            csv.display()
        );
    }
    for (n, row) in existing.rows.into_iter().enumerate() {
        let key = (row.cell.clone(), row.scenario.clone(), row.method.clone());
        let Some(&job) = index.get(&key) else {
            bail!(
                "--resume: {} line {}: episode (cell {}, scenario {}, method {}) is not in this \
                 evaluation; resume with the same --grid/--cells/--scenarios, --methods and --seed",
                csv.display(),
                n + 2,
                key.0,
                key.1,
                key.2
            );
        };
        if row.outcome.is_ok() {
            kept.entry(job).or_insert(row);
        }
    }
    Ok(kept)
}

/// A method as summary.json and methods.json record it: label, policy, files by content.
fn method_spec(m: &Method) -> summary::MethodSpec {
    summary::MethodSpec {
        label: m.label.clone(),
        policy: m.policy.clone(),
        files: m
            .files()
            .into_iter()
            .map(|(path, sha256)| summary::MethodFile { path, sha256 })
            .collect(),
    }
}

/// methods.json: written before the first episode, read by `--resume`.
const METHODS_FORMAT: &str = "mrta-eval-methods/1";

#[derive(serde::Serialize, serde::Deserialize)]
struct MethodsFile {
    format: String,
    methods: Vec<summary::MethodSpec>,
}

fn methods_file(plan: &Plan) -> MethodsFile {
    MethodsFile {
        format: METHODS_FORMAT.to_string(),
        methods: plan.methods.iter().map(method_spec).collect(),
    }
}

/// `--resume`: refuses to add rows of a method whose policy files are not the ones its kept
/// rows were run with (methods.json of the earlier run; a run without it is taken on trust,
/// with a note). The check is on the files' bytes: a file whose model card alone changed is
/// refused too.
fn check_methods(plan: &Plan, dir: &Path, quiet: bool) -> anyhow::Result<()> {
    let path = dir.join("methods.json");
    if !path.exists() {
        if !quiet {
            eprintln!(
                "--resume: {} has no methods.json (a run of an older build): the kept rows' \
                 policy files cannot be checked against this run's",
                dir.display()
            );
        }
        return Ok(());
    }
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("--resume: cannot read {}", path.display()))?;
    let earlier: MethodsFile = serde_json::from_str(&text)
        .ok()
        .filter(|m: &MethodsFile| m.format == METHODS_FORMAT)
        .ok_or_else(|| {
            anyhow::anyhow!(
                "--resume: {} is not a {METHODS_FORMAT} file",
                path.display()
            )
        })?;
    let now = methods_file(plan);
    for m in &now.methods {
        let Some(before) = earlier.methods.iter().find(|b| b.label == m.label) else {
            continue;
        };
        let sha = |files: &[summary::MethodFile]| -> Vec<String> {
            files.iter().map(|f| f.sha256.clone()).collect()
        };
        if sha(&before.files) != sha(&m.files) {
            let show = |files: &[summary::MethodFile]| -> String {
                if files.is_empty() {
                    "no file".to_string()
                } else {
                    files
                        .iter()
                        .map(|f| {
                            format!(
                                "{} (sha256 {})",
                                f.path,
                                &f.sha256[..12.min(f.sha256.len())]
                            )
                        })
                        .collect::<Vec<_>>()
                        .join(", ")
                }
            };
            bail!(
                "--resume: method {}: its rows in {} were run with {}, and it is now {}: the \
                 results would mix two policies; evaluate it into another --out, or under another \
                 label",
                m.label,
                dir.display(),
                show(&before.files),
                show(&m.files)
            );
        }
    }
    Ok(())
}

/// The CSV text of these rows, in plan order.
fn csv_text(rows: &BTreeMap<Job, Row>) -> String {
    let mut text = rows::header();
    for row in rows.values() {
        text.push_str(&row.line());
    }
    text
}

/// A duration as `1h02m`, `3m05s` or `12s`.
fn hms(seconds: f64) -> String {
    let s = seconds.max(0.0).round() as u64;
    if s >= 3600 {
        format!("{}h{:02}m", s / 3600, (s % 3600) / 60)
    } else if s >= 60 {
        format!("{}m{:02}s", s / 60, s % 60)
    } else {
        format!("{s}s")
    }
}

/// `mrta eval`.
pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    let plan = plan(args)?;
    let jobs_n = match args.jobs {
        Some(0) => bail!("--jobs must be at least 1"),
        Some(n) => n,
        None if args.engine == Engine::Swarm => 1,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let csv = args.out.join("results.csv");
    if args.out.exists() && !args.out.is_dir() {
        bail!("--out {} exists and is not a folder", args.out.display());
    }
    if csv.exists() && !args.resume {
        bail!(
            "{} exists; pass --resume to continue it, or choose another --out",
            csv.display()
        );
    }
    let mut done = if args.resume {
        check_methods(&plan, &args.out, args.quiet)?;
        resumed(&plan, &csv)?
    } else {
        BTreeMap::new()
    };
    if let Some(exact) = plan.methods.iter().find(|m| m.is_exact()) {
        let large: Vec<&str> = plan
            .cells
            .iter()
            .filter(|c| c.tasks > episode::EXACT_MAX_TASKS)
            .map(|c| c.name.as_str())
            .collect();
        if large.len() == plan.cells.len() {
            anyhow::bail!(
                "--methods: {} (the offline optimum) runs in cells of at most {} tasks, and no \
                 cell here is that small ({})",
                exact.label,
                episode::EXACT_MAX_TASKS,
                large.join(", ")
            );
        }
        if !large.is_empty() && !args.quiet {
            eprintln!(
                "mrta eval: {} (the offline optimum) runs in cells of at most {} tasks only; \
                 not in {}",
                exact.label,
                episode::EXACT_MAX_TASKS,
                large.join(", ")
            );
        }
    }
    // Everything is checked: from here on, files are written.
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create --out {}", args.out.display()))?;
    write_atomic(&csv, csv_text(&done))?;
    let methods =
        serde_json::to_string_pretty(&methods_file(&plan)).context("cannot encode methods.json")?;
    write_atomic(&args.out.join("methods.json"), format!("{methods}\n"))?;
    let kept = done.len();
    let all = plan.jobs();
    let mut todo: Vec<Job> = all
        .iter()
        .copied()
        .filter(|j| !done.contains_key(j))
        .collect();
    // Sample-major: every cell grows evenly, so a partial run is a smaller uniform one.
    todo.sort_by_key(|j| (j.sample, j.cell, j.method));
    let show = !args.quiet && std::io::stderr().is_terminal();
    if !args.quiet {
        eprintln!(
            "mrta eval: {}, {} cells, {} methods, {} episodes ({} kept from results.csv), \
             engine {}, {} jobs",
            plan.source,
            plan.cells.len(),
            plan.methods.len(),
            all.len(),
            kept,
            args.engine.name(),
            jobs_n.min(todo.len().max(1)),
        );
    }
    let mut file = std::fs::OpenOptions::new()
        .append(true)
        .open(&csv)
        .with_context(|| format!("cannot open {}", csv.display()))?;
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let started = Instant::now();
    let mut failed = 0usize;
    let mut ran = 0usize;
    let mut interrupted: Option<String> = None;
    let mut write_error: Option<anyhow::Error> = None;
    std::thread::scope(|scope| {
        let (tx, rx) = mpsc::channel::<(Job, Result<episode::Measured, Failure>)>();
        for _ in 0..jobs_n.min(todo.len()) {
            let tx = tx.clone();
            let (todo, plan, next, stop) = (&todo, &plan, &next, &stop);
            scope.spawn(move || loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                if i >= todo.len() || stop.load(Ordering::Relaxed) {
                    break;
                }
                let job = todo[i];
                let sample = &plan.cells[job.cell].samples[job.sample];
                let drill = args.drill_fail.as_deref() == Some(sample.id.as_str());
                let outcome = episode::run_episode(
                    &sample.scenario,
                    &plan.methods[job.method],
                    sample.seed,
                    args.engine,
                    drill,
                    args.exact_time_limit,
                );
                if tx.send((job, outcome)).is_err() {
                    break;
                }
            });
        }
        drop(tx);
        let mut last_shown: Option<Instant> = None;
        for (job, outcome) in rx {
            let outcome = match outcome {
                Ok(m) => Ok(m),
                Err(Failure::Error(e)) => Err(e),
                Err(Failure::Interrupted(e)) => {
                    stop.store(true, Ordering::Relaxed);
                    interrupted.get_or_insert(e);
                    continue;
                }
            };
            if write_error.is_some() {
                continue;
            }
            let (cell, scenario, method) = plan.key(job);
            let row = Row {
                cell,
                scenario,
                method,
                outcome,
            };
            // The whole row in one write, flushed: a killed run leaves whole rows only.
            if let Err(e) = file
                .write_all(row.line().as_bytes())
                .and_then(|()| file.flush())
            {
                write_error = Some(
                    anyhow::Error::new(e).context(format!("cannot append to {}", csv.display())),
                );
                stop.store(true, Ordering::Relaxed);
                continue;
            }
            ran += 1;
            failed += usize::from(row.outcome.is_err());
            done.insert(job, row);
            if show
                && (ran == todo.len() || last_shown.is_none_or(|t| t.elapsed().as_millis() >= 200))
            {
                last_shown = Some(Instant::now());
                let elapsed = started.elapsed().as_secs_f64();
                let eta = elapsed / ran as f64 * (todo.len() - ran) as f64;
                eprint!(
                    "\r  episodes {:>6}/{}  failed {}  elapsed {}  ETA {}   ",
                    kept + ran,
                    all.len(),
                    failed,
                    hms(elapsed),
                    hms(eta)
                );
            }
        }
    });
    if show && ran > 0 {
        eprintln!();
    }
    if let Some(e) = write_error {
        return Err(e);
    }
    if let Some(e) = interrupted {
        bail!(
            "{e}; {} of {} episodes are in {}: continue with the same command and --resume",
            done.len(),
            all.len(),
            csv.display()
        );
    }
    // The final file, in plan order (same rows as appended).
    write_atomic(&csv, csv_text(&done))?;
    let meta = summary::Meta {
        source: plan.source.clone(),
        preset: plan.preset.map(|p| p.name().to_string()),
        engine: args.engine.name().to_string(),
        samples: plan
            .cells
            .iter()
            .map(|c| c.samples.len())
            .max()
            .unwrap_or(0),
        seed: args.seed,
        first_seed: grid::sample_seed(args.seed, 0),
        methods: plan.methods.iter().map(method_spec).collect(),
    };
    let cells: Vec<String> = plan.cells.iter().map(|c| c.name.clone()).collect();
    let rows: Vec<Row> = done.into_values().collect();
    let sum = summary::build(meta, &cells, &rows);
    let json = serde_json::to_string_pretty(&sum).context("cannot encode summary.json")?;
    write_atomic(&args.out.join("summary.json"), format!("{json}\n"))?;
    let svg = svg::boxplots(&sum, &rows);
    let doc = report::document(&sum);
    write_atomic(&args.out.join("report.md"), report::markdown(&doc))?;
    write_atomic(&args.out.join("report.html"), report::html(&doc, &svg))?;
    write_atomic(&args.out.join("boxplots.svg"), &svg)?;
    let failed_total = rows.iter().filter(|r| r.outcome.is_err()).count();
    if !args.quiet {
        println!(
            "{} episodes ({kept} kept, {ran} run), {failed_total} failed; wrote {}: results.csv, \
             methods.json, summary.json, report.md, report.html, boxplots.svg",
            rows.len(),
            args.out.display()
        );
    }
    if failed_total > 0 {
        bail!(
            "{failed_total} of {} episodes failed; their rows in {} give the errors",
            rows.len(),
            csv.display()
        );
    }
    Ok(())
}
