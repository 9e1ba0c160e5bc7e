//! `mrta train --method ppo`: iterations of rollouts and updates from `--init` (or `--resume`),
//! a curve point and a checkpoint per iteration, then the export and the evaluation.

use std::path::Path;

use mrta_policy::arch::Arch;
use mrta_policy::contract::Size;

use super::{curve_csv, Ppo, PpoCheckpoint, PpoConfig, StageSpan, ROLLOUT_SEED};
use crate::cli::TrainArgs;
use crate::imitate::{Checkpoint, TrainConfig};
use crate::output::{self, sibling, write_policy, Card, Report};
use crate::plot::Series;

/// Whether `a` and `b` name the same file, compared as files, not as spellings (`./a.ckpt` is
/// `a.ckpt`).
fn same_file(a: &Path, b: &Path) -> bool {
    let full = |p: &Path| {
        let dir = p.parent().filter(|d| !d.as_os_str().is_empty());
        let dir = dir.map_or_else(|| Path::new(".").canonicalize(), |d| d.canonicalize());
        dir.map(|d| d.join(p.file_name().unwrap_or_default())).ok()
    };
    a == b || (full(a).is_some() && full(a) == full(b))
}

/// `--arch`: the checkpoint's weights under an architecture with the same parameters (a CapAM
/// checkpoint as capam-busy); nothing without it.
fn rearchitect(config: &mut TrainConfig, arch: Option<&str>, path: &Path) -> anyhow::Result<()> {
    let Some(name) = arch else {
        return Ok(());
    };
    let to = mrta_policy::cli::parse_arch(name).map_err(|e| anyhow::anyhow!("--arch: {e}"))?;
    let from = config.arch()?;
    anyhow::ensure!(
        to.same_parameters(from),
        "--arch {name}: the --init checkpoint {} is a {} network, whose weights fit only an \
         architecture with the same parameters (capam and capam-busy)",
        path.display(),
        from.name()
    );
    config.arch = to.name().to_string();
    Ok(())
}

/// What the model card says of an imitation checkpoint PPO starts from: its file, its
/// architecture, its teacher and worlds, e.g. `capam-busy.ckpt: capam taught by
/// lookahead-busy:4 on bigcam cells 50x6, 100x12`.
fn imitation_text(c: &Checkpoint, path: &Path) -> String {
    let worlds = if c.cells.is_empty() {
        format!("{} {}x{}", c.config.preset, c.config.tasks, c.config.robots)
    } else {
        let cells: Vec<String> = c.cells.iter().map(|c| c.to_string()).collect();
        format!("{} cells {}", c.config.preset, cells.join(", "))
    };
    let follow = c
        .follow
        .as_deref()
        .map(|f| {
            format!(
                ", in the states of {}",
                crate::output::card_file(Path::new(f))
            )
        })
        .unwrap_or_default();
    format!(
        "{}: {} taught by {} on {worlds}{follow}",
        crate::output::card_file(path),
        c.config.arch,
        c.teacher
    )
}

/// `--init FILE.onnx`: the trained network of a policy file this project wrote (a shipped
/// file, a soup), its configuration from the file (architecture, hyperparameters, sizes, task
/// graph) and the command line (preset, batch, learning rate, seed), and what the card says of
/// it: the file's name and the first 12 hex digits of its SHA-256. PPO goes on from its
/// weights with a new critic and new optimiser moments (a file holds neither).
pub(super) fn policy_file_start(
    args: &TrainArgs,
    path: &Path,
) -> anyhow::Result<(TrainConfig, Vec<Vec<f32>>, String)> {
    use anyhow::Context as _;
    let (model, bytes) = mrta_policy::tools::read_model(path)?;
    let trained = mrta_policy::tools::trained_weights(&model).with_context(|| {
        format!(
            "--init {}: not a trained policy file of this project (PPO starts from a file \
             `mrta train` or `mrta policy average` wrote, or from a checkpoint)",
            path.display()
        )
    })?;
    let spec = trained.spec;
    let fixed = |size: Size, what: &str| match size {
        Size::Fixed(n) => Ok(n),
        Size::Dynamic => Err(anyhow::anyhow!(
            "--init {}: its {what} are dynamic; PPO trains at a fixed crop (write the file at \
             its training size with `mrta policy resize`)",
            path.display()
        )),
    };
    let mut config = TrainConfig {
        arch: spec.arch.name().to_string(),
        hyper: spec.hyper,
        preset: args.preset.clone(),
        tasks: fixed(spec.tasks, "tasks")?,
        robots: u32::try_from(fixed(spec.robots, "robots")?).context("the file's robots")?,
        scenarios: args.scenarios,
        validation: args.validation,
        batch: args.batch,
        lr: args.lr.unwrap_or(1e-3),
        seed: args.seed,
        td: match spec.task_graph {
            mrta_policy::contract::TaskGraph::Feature => None,
            mrta_policy::contract::TaskGraph::Topological(td) => Some(td),
        },
    };
    rearchitect(&mut config, args.arch.as_deref(), path)?;
    let sha = mrta_common::files::sha256_hex(&bytes);
    // The start file's own description goes into the card, so its lineage is not lost.
    let described = trained
        .metadata
        .iter()
        .find(|(k, _)| k == "mrta.description")
        .map(|(_, v)| format!(", whose card reads: {v}"))
        .unwrap_or_default();
    let init = format!(
        "{} (sha256 {}){FILE_START}{}{described}",
        crate::output::card_file(path),
        &sha[..12],
        config.label()
    );
    Ok((config, trained.weights, init))
}

/// How `mrta.train.init` names a policy file that PPO started from (`--init FILE.onnx`),
/// after its name and hash.
const FILE_START: &str = ": the policy file, ";

/// Whether a run started from a policy file (its `mrta.train.init`), not a checkpoint.
fn started_from_file(init: &str) -> bool {
    init.contains(FILE_START)
}

/// The PPO settings of the command line for a network of `config`.
fn ppo_config(args: &TrainArgs, config: &TrainConfig) -> anyhow::Result<PpoConfig> {
    let arch = config.arch()?;
    let incentive = arch == Arch::BigCam || arch.is_residual();
    Ok(PpoConfig {
        episodes: args.episodes,
        epsilon: args.epsilon,
        own_row: args.own_row,
        entropy: args.entropy,
        epochs: args.epochs,
        minibatch: args.batch,
        lr: args.lr.unwrap_or(if incentive { 1e-5 } else { 3e-5 }),
        seed: args.seed,
        cells: args.cells.clone(),
        credit: args.credit,
        hard: args.hard,
        ..PpoConfig::default()
    })
}

/// `mrta train --method ppo`.
pub fn drive(args: &TrainArgs, command: &str) -> anyhow::Result<Report> {
    let ckpt = sibling(&args.out, "ckpt");
    let mut run = match (&args.resume, &args.init) {
        (Some(path), _) => {
            let c = PpoCheckpoint::load(path)?;
            eprintln!(
                "resuming {} at iteration {} (from {}; {})",
                path.display(),
                c.iteration,
                c.init,
                c.config.label()
            );
            Ppo::resume(c)?
        }
        (None, Some(path)) => {
            anyhow::ensure!(
                !same_file(&ckpt, path),
                "--out {} would overwrite the --init checkpoint {}: choose another --out",
                args.out.display(),
                path.display()
            );
            if path.extension().is_some_and(|e| e == "onnx") {
                let (config, weights, init) = policy_file_start(args, path)?;
                let ppo = ppo_config(args, &config)?;
                eprintln!(
                    "PPO from the policy file {} ({}; a new critic)",
                    path.display(),
                    config.label()
                );
                Ppo::from_weights(config, weights, ppo, init)?
            } else if PpoCheckpoint::is_ppo(path)? {
                let mut c = PpoCheckpoint::load(path)?;
                anyhow::ensure!(
                    args.iterations > c.iteration,
                    "--iterations {}: the --init PPO run {} has already run {} iterations; \
                     --iterations counts the run's iterations in all, so give more",
                    args.iterations,
                    path.display(),
                    c.iteration
                );
                rearchitect(&mut c.config, args.arch.as_deref(), path)?;
                let ppo = ppo_config(args, &c.config)?;
                eprintln!(
                    "PPO continued from {} at iteration {} with new settings ({}; a new stage \
                     from iteration {})",
                    path.display(),
                    c.iteration,
                    c.config.label(),
                    c.iteration + 1
                );
                Ppo::continued(c, ppo, crate::output::card_file(path))?
            } else {
                let mut c = Checkpoint::load(path)?;
                let taught = imitation_text(&c, path);
                let before = c.config.arch.clone();
                rearchitect(&mut c.config, args.arch.as_deref(), path)?;
                let init = if c.config.arch == before {
                    taught
                } else {
                    format!("{taught}, its weights run as {}", c.config.arch)
                };
                let ppo = ppo_config(args, &c.config)?;
                eprintln!(
                    "PPO from {} (imitation step {}; {})",
                    path.display(),
                    c.step,
                    c.config.label()
                );
                Ppo::from_imitation(c, ppo, init)?
            }
        }
        (None, None) => {
            anyhow::bail!(
                "--method ppo needs --init IMITATION.ckpt, PPO.ckpt or POLICY.onnx (or --resume)"
            )
        }
    };
    let first = run.iteration;
    let session = std::time::Instant::now();
    while run.iteration < args.iterations {
        let p = run.iterate()?;
        let done = run.iteration - first;
        let rate = session.elapsed().as_secs_f64() / done as f64;
        eprintln!(
            "iteration {}/{} {p} {rate:.1} s/iteration",
            p.iteration, args.iterations
        );
        run.checkpoint()?.save(&ckpt)?;
        write_curve(&run, &args.out)?;
    }
    run.checkpoint()?.save(&ckpt)?;
    write_curve(&run, &args.out)?;
    let seconds = run.seconds();
    let model = run.net.export()?;
    let c = &run.config;
    let kind = run.net.kind.name();
    let p = &run.ppo;
    let centred = c.arch == Arch::BigCamResidualCentred.name();
    // Each stage's settings: one stage reads as before stages existed.
    let stages = run.stage_spans();
    let settings = |s: &PpoConfig| {
        format!(
            "entropy {}, lr {}{}{}{}",
            s.entropy,
            s.lr,
            if s.credit > 0.0 {
                format!(
                    ", {} of the reward credited per delivery (each trip's own part of the \
                     completion rate)",
                    s.credit
                )
            } else {
                String::new()
            },
            if s.hard > 0.0 {
                format!(
                    ", each episode weighted (mean expert completion in its world / the \
                     expert's on it)^{}",
                    s.hard
                )
            } else {
                String::new()
            },
            if kind != "direct" {
                format!(
                    ", epsilon {}{}",
                    s.epsilon,
                    if s.own_row { ", own row drawn" } else { "" }
                )
            } else {
                String::new()
            }
        )
    };
    let worlds = |s: &PpoConfig| {
        let cells: Vec<String> = s.cells.iter().map(|c| c.to_string()).collect();
        format!("worlds of {} in turn", cells.join(", "))
    };
    // The episode reward is all of it only where no share is credited per delivery.
    let reward = if stages.iter().any(|s| s.ppo.credit > 0.0) {
        "reward the completion rate less the expert's on the same scenario (the part not \
         credited per delivery)"
    } else {
        "reward the completion rate less the expert's on the same scenario"
    };
    let schedule = if let [StageSpan { ppo: s, .. }] = stages[..] {
        format!(
            "{} iterations of {} episodes, {reward}, clip {}, GAE gamma {} lambda {}, {}",
            run.iteration,
            s.episodes,
            s.clip,
            s.gamma,
            s.lambda,
            settings(s)
        )
    } else {
        let parts: Vec<String> = stages
            .iter()
            .map(
                |&StageSpan {
                     first,
                     last,
                     ppo: s,
                     ..
                 }| {
                    format!(
                        "iterations {first}-{last}: {} episodes each, {}{}",
                        s.episodes,
                        settings(s),
                        if s.cells.is_empty() {
                            String::new()
                        } else {
                            format!(", on {}", worlds(s))
                        }
                    )
                },
            )
            .collect();
        format!(
            "{} iterations in {} stages ({}), {reward}, clip {}, GAE gamma {} lambda {}",
            run.iteration,
            stages.len(),
            parts.join("; "),
            p.clip,
            p.gamma,
            p.lambda
        )
    };
    let first_init = stages[0].init;
    let from_file = started_from_file(first_init);
    let card = Card {
        description: format!(
            "{} {kind} policy: {} ({first_init}), then PPO on the local engine \
             (mrta train --method ppo, {schedule})",
            c.arch,
            if kind == "residual" {
                format!(
                    "a bounded log-correction (at most {} in absolute value{}) of the expert \
                     incentive on the {}x{} crop, the expert's weights on the rest of the \
                     bigraph, one matching over the whole; it starts as the expert",
                    mrta_policy::arch::nets::RESIDUAL_BOUND * if centred { 2.0 } else { 1.0 },
                    if centred {
                        ", centred on each robot's open tasks"
                    } else {
                        ""
                    },
                    c.tasks,
                    c.robots
                )
            } else if from_file {
                "a trained policy file".to_string()
            } else {
                "an imitation run".to_string()
            },
        ),
        trained_on: format!(
            "preset {} {}x{}: {}PPO rollouts seeds {}..{}{}",
            c.preset,
            c.tasks,
            c.robots,
            if from_file {
                "the start file's training (mrta.train.init), then ".to_string()
            } else {
                format!("imitation seeds 0..{}, ", c.scenarios)
            },
            ROLLOUT_SEED,
            ROLLOUT_SEED + run.first_rollout(),
            match stages[..] {
                [StageSpan { ppo: s, .. }] if !s.cells.is_empty() => format!(" on {}", worlds(s)),
                _ => String::new(),
            }
        ),
        command,
        method: "ppo",
        train: std::iter::once(("init", first_init.to_string()))
            .chain((stages.len() > 1).then(|| {
                // The checkpoint each stage started from.
                let parts: Vec<String> = stages
                    .iter()
                    .map(|s| format!("{}-{} from {}", s.first, s.last, s.init))
                    .collect();
                ("stages", parts.join("; "))
            }))
            .chain([
                ("iterations", run.iteration.to_string()),
                ("episodes", p.episodes.to_string()),
            ])
            .collect(),
        seconds,
    };
    let evaluation = write_policy(model, &card, c, &args.out, args.eval)?;
    Ok(Report {
        steps: run.iteration,
        seconds,
        train_samples: run.curve.iter().map(|p| p.decisions).sum(),
        evaluation,
    })
}

/// The PPO curve beside `out`: the rollout completion per iteration.
fn write_curve(run: &Ppo, out: &Path) -> anyhow::Result<()> {
    let curve = &run.curve;
    output::write_curve(
        out,
        &curve_csv(curve),
        &format!(
            "PPO: {} {}x{}",
            run.config.arch, run.config.tasks, run.config.robots
        ),
        "iteration",
        "rollout completion (%)",
        &[
            Series {
                name: "rollout completion".into(),
                points: curve
                    .iter()
                    .map(|p| (p.iteration as f64, p.completion))
                    .collect(),
            },
            Series {
                name: "expert, same scenarios".into(),
                points: curve
                    .iter()
                    .map(|p| (p.iteration as f64, p.expert_completion))
                    .collect(),
            },
        ],
    )
}
