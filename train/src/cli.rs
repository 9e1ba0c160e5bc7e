//! `mrta train`: imitation of the expert, checkpoints, resume, the curve as CSV and SVG, the
//! export as a policy file and a held-out evaluation beside the expert and Feas-Rnd.

use std::io::IsTerminal as _;
use std::path::{Path, PathBuf};

use clap::{Args, ValueEnum};
use mrta_policy::arch::Hyper;
use mrta_policy::writer::{encode, set_meta};

use crate::data;
use crate::eval::{evaluate, Stats, HELD_OUT_SEED};
use crate::imitate::{curve_csv, Checkpoint, TrainConfig, Trainer};
use crate::plot::{svg, write_atomic, Series};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PolicyKind {
    /// Edge weights of the bigraph (BiG-CAM).
    Incentive,
    /// The next task directly (CapAM; or MLP with --arch mlp).
    Direct,
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// What the policy outputs.
    #[arg(long, value_enum)]
    pub kind: PolicyKind,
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
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Seed of the initial weights and the batches.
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
            PolicyKind::Incentive => "bigcam",
            PolicyKind::Direct => "capam",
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
        lr: args.lr,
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
            let kind_ok = matches!(
                (args.kind, config.arch.as_str()),
                (PolicyKind::Incentive, "bigcam") | (PolicyKind::Direct, "capam" | "mlp")
            );
            anyhow::ensure!(
                kind_ok,
                "--arch {} does not give a {:?} policy (incentive: bigcam; direct: capam, mlp)",
                config.arch,
                args.kind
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
    set_meta(&mut model, "mrta.train.steps", &trainer.step.to_string());
    set_meta(&mut model, "mrta.train.seconds", &format!("{seconds:.0}"));
    let tmp = sibling(&args.out, "eval.onnx");
    write_atomic(&tmp, &encode(&model))?;
    let mut evaluation = Vec::new();
    if args.eval > 0 {
        eprintln!("held-out evaluation on {} unseen scenarios", args.eval);
        let preset = c.preset()?;
        let held_out = data::scenarios(preset, c.tasks, c.robots, HELD_OUT_SEED, args.eval);
        let file = tmp.to_string_lossy().to_string();
        let mut ours = evaluate(&file, &held_out, 0)?;
        ours.policy = args.out.display().to_string();
        evaluation.push(ours);
        evaluation.push(evaluate("expert", &held_out, 0)?);
        evaluation.push(evaluate("feas-rnd", &held_out, 0)?);
        for s in &evaluation {
            eprintln!("  {s}");
        }
        let card = serde_json::to_string(&evaluation)?;
        set_meta(&mut model, "mrta.train.held_out", &card);
    }
    std::fs::remove_file(&tmp).ok();
    write_atomic(&args.out, &encode(&model))?;
    Ok(Report {
        steps: trainer.step,
        seconds,
        train_samples: trainer.train_samples(),
        evaluation,
    })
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
