//! `mrta train`: imitation of the expert or PPO fine-tuning on the local engine, checkpoints,
//! resume, the curve as CSV and SVG, the export as a policy file and a held-out evaluation beside
//! the expert and Feas-Rnd.

use std::io::IsTerminal as _;
use std::path::{Path, PathBuf};

use clap::{Args, ValueEnum};
use mrta_policy::arch::Hyper;
use mrta_policy::writer::{encode, set_meta};

use crate::data;
use crate::eval::{evaluate, Stats, HELD_OUT_SEED};
use crate::imitate::{curve_csv, Checkpoint, TrainConfig, Trainer};
use crate::plot::{svg, write_atomic, Series};
use crate::ppo::{curve_csv as ppo_curve_csv, Ppo, PpoCheckpoint, PpoConfig, ROLLOUT_SEED};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PolicyKind {
    /// Edge weights of the bigraph (BiG-CAM).
    Incentive,
    /// The next task directly (CapAM; or MLP with --arch mlp).
    Direct,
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
    /// Architecture: bigcam (incentive); capam or mlp (direct). Default: by --kind.
    #[arg(long)]
    pub arch: Option<String>,
    /// Scenario preset of the training, validation and held-out scenarios.
    #[arg(long, default_value = "bigcam")]
    pub preset: String,
    /// Tasks per scenario (also the policy's fixed T).
    #[arg(long, default_value_t = 50)]
    pub tasks: usize,
    /// Robots per scenario (also the policy's fixed R).
    #[arg(long, default_value_t = 6)]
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
    /// Training scenarios (seeds 0..N): every expert decision of each is a sample.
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
    /// Encoder layers (papers: 2 to 3).
    #[arg(long, default_value_t = Hyper::PAPER.layers)]
    pub layers: usize,
    /// A curve point (validation) every N steps.
    #[arg(long, default_value_t = 50)]
    pub log_every: u64,
    /// A checkpoint every N steps (and at the end).
    #[arg(long, default_value_t = 200)]
    pub checkpoint_every: u64,
    /// Also keep each periodic checkpoint as OUT.stepNNNNNN.ckpt (for `mrta analyze sinkhorn`).
    #[arg(long)]
    pub keep_checkpoints: bool,
    /// PPO: the imitation checkpoint to fine-tune (its configuration is kept).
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
}

/// `OUT` with its extension replaced by `ext` (`policy.onnx` -> `policy.ckpt`).
pub fn sibling(out: &Path, ext: &str) -> PathBuf {
    out.with_extension(ext)
}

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

fn config_of(args: &TrainArgs) -> TrainConfig {
    let arch = args.arch.clone().unwrap_or_else(|| {
        match args.kind {
            Some(PolicyKind::Incentive) => "bigcam",
            Some(PolicyKind::Direct) | None => "capam",
        }
        .to_string()
    });
    TrainConfig {
        arch,
        hyper: Hyper {
            hidden: args.hidden,
            layers: args.layers,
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
    }
}

/// What a finished `mrta train` did.
#[derive(Debug)]
pub struct Report {
    pub steps: u64,
    pub seconds: f64,
    pub train_samples: usize,
    pub evaluation: Vec<Stats>,
}

/// `mrta train`.
pub fn run(args: &TrainArgs, command: &str) -> anyhow::Result<Report> {
    anyhow::ensure!(
        args.out.extension().is_some_and(|e| e == "onnx"),
        "--out {}: the policy file must end in .onnx",
        args.out.display()
    );
    if args.method == Method::Ppo {
        return run_ppo(args, command);
    }
    let ckpt = sibling(&args.out, "ckpt");
    let mut trainer = match &args.resume {
        Some(path) => {
            let c = Checkpoint::load(path)?;
            eprintln!(
                "resuming {} at step {} (its configuration: {} {} {}x{})",
                path.display(),
                c.step,
                c.config.arch,
                c.config.preset,
                c.config.tasks,
                c.config.robots
            );
            Trainer::resume(c)?
        }
        None => {
            let config = config_of(args);
            let kind = args
                .kind
                .ok_or_else(|| anyhow::anyhow!("a new imitation run needs --kind"))?;
            let kind_ok = matches!(
                (kind, config.arch.as_str()),
                (PolicyKind::Incentive, "bigcam") | (PolicyKind::Direct, "capam" | "mlp")
            );
            anyhow::ensure!(
                kind_ok,
                "--arch {} does not give a {:?} policy (incentive: bigcam; direct: capam, mlp)",
                config.arch,
                kind
            );
            Trainer::new(config)?
        }
    };
    eprintln!(
        "{} training samples, {} validation samples (expert episodes); {} parameters",
        trainer.train_samples(),
        trainer.validation_samples(),
        trainer.net.parameter_count()
    );
    let first = trainer.step;
    let mut progress = Progress {
        tty: std::io::stderr().is_terminal(),
        total: args.steps,
        last_decile: 10 * first / args.steps.max(1),
    };
    let session = std::time::Instant::now();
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
    let mut model = trainer.net.export()?;
    let c = &trainer.config;
    let name = format!("{}-imitation-{}-{}x{}", c.arch, c.preset, c.tasks, c.robots);
    set_meta(&mut model, "mrta.name", &name);
    set_meta(
        &mut model,
        "mrta.description",
        &format!(
            "{} {} policy trained by imitation of the expert (BiG-MRTA) {} (mrta train, {} \
             steps, batch {}, lr {}, {} training scenarios)",
            c.arch,
            match trainer.net.kind {
                mrta_policy::contract::Kind::Incentive => "incentive",
                mrta_policy::contract::Kind::Direct => "direct",
            },
            match trainer.net.kind {
                mrta_policy::contract::Kind::Incentive => "incentive weights",
                mrta_policy::contract::Kind::Direct => "choices",
            },
            trainer.step,
            c.batch,
            c.lr,
            c.scenarios
        ),
    );
    set_meta(
        &mut model,
        "mrta.trained_on",
        &format!(
            "preset {} {}x{}, seeds 0..{}",
            c.preset, c.tasks, c.robots, c.scenarios
        ),
    );
    set_meta(&mut model, "mrta.train.command", command);
    set_meta(&mut model, "mrta.train.method", "imitation");
    set_meta(&mut model, "mrta.train.steps", &trainer.step.to_string());
    set_meta(&mut model, "mrta.train.seconds", &format!("{seconds:.0}"));
    let evaluation = evaluate_and_write(model, c, &args.out, args.eval)?;
    Ok(Report {
        steps: trainer.step,
        seconds,
        train_samples: trainer.train_samples(),
        evaluation,
    })
}

/// Writes the policy file of `model` after a held-out evaluation of `eval` scenarios (0: none)
/// beside the expert and Feas-Rnd, whose results join the model card.
fn evaluate_and_write(
    mut model: mrta_policy::tract_onnx::pb::ModelProto,
    c: &TrainConfig,
    out: &Path,
    eval: usize,
) -> anyhow::Result<Vec<Stats>> {
    // The evaluation runs the file as a policy: a temporary copy, removed on every path.
    let tmp = sibling(out, "eval.onnx");
    write_atomic(&tmp, &encode(&model))?;
    let evaluation = held_out_evaluation(&tmp, c, out, eval);
    std::fs::remove_file(&tmp).ok();
    let evaluation = evaluation?;
    if !evaluation.is_empty() {
        let card = serde_json::to_string(&evaluation)?;
        set_meta(&mut model, "mrta.train.held_out", &card);
    }
    write_atomic(out, &encode(&model))?;
    Ok(evaluation)
}

/// The policy file `file` (to be written as `out`), the expert and Feas-Rnd on `eval` held-out
/// scenarios.
fn held_out_evaluation(
    file: &Path,
    c: &TrainConfig,
    out: &Path,
    eval: usize,
) -> anyhow::Result<Vec<Stats>> {
    let mut evaluation = Vec::new();
    if eval > 0 {
        eprintln!("held-out evaluation on {eval} unseen scenarios");
        let preset = c.preset()?;
        let held_out = data::scenarios(preset, c.tasks, c.robots, HELD_OUT_SEED, eval);
        let mut ours = evaluate(&file.to_string_lossy(), &held_out, 0)?;
        ours.policy = out.display().to_string();
        evaluation.push(ours);
        evaluation.push(evaluate("expert", &held_out, 0)?);
        evaluation.push(evaluate("feas-rnd", &held_out, 0)?);
        for s in &evaluation {
            eprintln!("  {s}");
        }
    }
    Ok(evaluation)
}

/// `mrta train --method ppo`: iterations of rollouts and updates from `--init` (or `--resume`),
/// a curve point and a checkpoint per iteration, then the export and the evaluation.
fn run_ppo(args: &TrainArgs, command: &str) -> anyhow::Result<Report> {
    let ckpt = sibling(&args.out, "ckpt");
    let mut run = match (&args.resume, &args.init) {
        (Some(path), _) => {
            let c = PpoCheckpoint::load(path)?;
            eprintln!(
                "resuming {} at iteration {} (from {}; {} {} {}x{})",
                path.display(),
                c.iteration,
                c.init,
                c.config.arch,
                c.config.preset,
                c.config.tasks,
                c.config.robots
            );
            Ppo::resume(c)?
        }
        (None, Some(path)) => {
            // Compared as files, not as spellings (`./a.ckpt` is `a.ckpt`).
            let same = |a: &Path, b: &Path| {
                let full = |p: &Path| {
                    let dir = p.parent().filter(|d| !d.as_os_str().is_empty());
                    let dir =
                        dir.map_or_else(|| Path::new(".").canonicalize(), |d| d.canonicalize());
                    dir.map(|d| d.join(p.file_name().unwrap_or_default())).ok()
                };
                a == b || (full(a).is_some() && full(a) == full(b))
            };
            anyhow::ensure!(
                !same(&ckpt, path),
                "--out {} would overwrite the --init checkpoint {}: choose another --out",
                args.out.display(),
                path.display()
            );
            let c = Checkpoint::load(path)?;
            let incentive = matches!(c.config.arch()?, mrta_policy::arch::Arch::BigCam);
            let ppo = PpoConfig {
                episodes: args.episodes,
                epsilon: args.epsilon,
                own_row: args.own_row,
                entropy: args.entropy,
                epochs: args.epochs,
                minibatch: args.batch,
                lr: args.lr.unwrap_or(if incentive { 1e-5 } else { 3e-5 }),
                seed: args.seed,
                ..PpoConfig::default()
            };
            eprintln!(
                "PPO from {} (imitation step {}; {} {} {}x{})",
                path.display(),
                c.step,
                c.config.arch,
                c.config.preset,
                c.config.tasks,
                c.config.robots
            );
            Ppo::from_imitation(c, ppo, path.display().to_string())?
        }
        (None, None) => anyhow::bail!("--method ppo needs --init IMITATION.ckpt (or --resume)"),
    };
    let first = run.iteration;
    let session = std::time::Instant::now();
    while run.iteration < args.iterations {
        let p = run.iterate()?;
        let done = run.iteration - first;
        let rate = session.elapsed().as_secs_f64() / done as f64;
        eprintln!(
            "iteration {}/{} rollout completion {:.2} % policy loss {:.4} value loss {:.4} \
             entropy {:.4} clipped {:.2} ({} decisions, {} in the policy loss) {:.1} s/iteration",
            p.iteration,
            args.iterations,
            p.completion,
            p.policy_loss,
            p.value_loss,
            p.entropy,
            p.clip_fraction,
            p.decisions,
            p.policy_decisions,
            rate
        );
        run.checkpoint()?.save(&ckpt)?;
        write_ppo_curve(&run, &args.out)?;
    }
    run.checkpoint()?.save(&ckpt)?;
    write_ppo_curve(&run, &args.out)?;
    let seconds = run.seconds();
    let mut model = run.net.export()?;
    let c = &run.config;
    let kind = match run.net.kind {
        mrta_policy::contract::Kind::Incentive => "incentive",
        mrta_policy::contract::Kind::Direct => "direct",
    };
    let p = &run.ppo;
    set_meta(
        &mut model,
        "mrta.name",
        &format!("{}-ppo-{}-{}x{}", c.arch, c.preset, c.tasks, c.robots),
    );
    set_meta(
        &mut model,
        "mrta.description",
        &format!(
            "{} {kind} policy: imitation of the expert ({}), then PPO on the local engine \
             (mrta train --method ppo, {} iterations of {} episodes, reward the completion \
             rate less the expert's on the same scenario, clip {}, GAE gamma {} lambda {}, entropy {}, lr {}{})",
            c.arch,
            run.init,
            run.iteration,
            p.episodes,
            p.clip,
            p.gamma,
            p.lambda,
            p.entropy,
            p.lr,
            if kind == "incentive" {
                format!(
                    ", epsilon {}{}",
                    p.epsilon,
                    if p.own_row { ", own row drawn" } else { "" }
                )
            } else {
                String::new()
            }
        ),
    );
    set_meta(
        &mut model,
        "mrta.trained_on",
        &format!(
            "preset {} {}x{}: imitation seeds 0..{}, PPO rollouts seeds {}..{}",
            c.preset,
            c.tasks,
            c.robots,
            c.scenarios,
            ROLLOUT_SEED,
            ROLLOUT_SEED + run.iteration * p.episodes as u64
        ),
    );
    set_meta(&mut model, "mrta.train.command", command);
    set_meta(&mut model, "mrta.train.method", "ppo");
    set_meta(&mut model, "mrta.train.init", &run.init);
    set_meta(
        &mut model,
        "mrta.train.iterations",
        &run.iteration.to_string(),
    );
    set_meta(&mut model, "mrta.train.episodes", &p.episodes.to_string());
    set_meta(&mut model, "mrta.train.seconds", &format!("{seconds:.0}"));
    let evaluation = evaluate_and_write(model, c, &args.out, args.eval)?;
    Ok(Report {
        steps: run.iteration,
        seconds,
        train_samples: run.curve.iter().map(|p| p.decisions).sum(),
        evaluation,
    })
}

fn write_ppo_curve(run: &Ppo, out: &Path) -> anyhow::Result<()> {
    let curve = &run.curve;
    write_atomic(&sibling(out, "curve.csv"), ppo_curve_csv(curve).as_bytes())?;
    let chart = svg(
        &format!(
            "PPO: {} {}x{}",
            run.config.arch, run.config.tasks, run.config.robots
        ),
        "iteration",
        "rollout completion (%)",
        &[Series {
            name: "rollout completion".into(),
            points: curve
                .iter()
                .map(|p| (p.iteration as f64, p.completion))
                .collect(),
        }],
    );
    write_atomic(&sibling(out, "curve.svg"), chart.as_bytes())?;
    Ok(())
}

fn write_curve(trainer: &Trainer, out: &Path) -> anyhow::Result<()> {
    let curve = &trainer.curve;
    write_atomic(&sibling(out, "curve.csv"), curve_csv(curve).as_bytes())?;
    let pts = |f: fn(&crate::imitate::CurvePoint) -> f64| -> Vec<(f64, f64)> {
        curve.iter().map(|p| (p.step as f64, f(p))).collect()
    };
    let chart = svg(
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
    );
    write_atomic(&sibling(out, "curve.svg"), chart.as_bytes())?;
    Ok(())
}
