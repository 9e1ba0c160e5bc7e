//! What a training run leaves beside its `--out`, the same way for imitation and PPO: the curve
//! (`OUT.curve.csv` and `OUT.curve.svg`), and the policy file with its model card and the
//! held-out evaluation beside the expert and Feas-Rnd.

use std::path::{Path, PathBuf};

use mrta_common::files::write_atomic;
use mrta_policy::tract_onnx::pb::ModelProto;
use mrta_policy::writer::{encode, set_meta};

use crate::data;
use crate::eval::{evaluate, Stats, HELD_OUT_SEED};
use crate::imitate::TrainConfig;
use crate::plot::{svg, Series};

/// `OUT` with its extension replaced by `ext` (`policy.onnx` -> `policy.ckpt`).
pub fn sibling(out: &Path, ext: &str) -> PathBuf {
    out.with_extension(ext)
}

/// What a finished `mrta train` did.
#[derive(Debug)]
pub struct Report {
    pub steps: u64,
    pub seconds: f64,
    pub train_samples: usize,
    pub evaluation: Vec<Stats>,
}

/// Writes a run's curve beside `out`: `csv` as `OUT.curve.csv`, and `series` charted as
/// `OUT.curve.svg`.
pub fn write_curve(
    out: &Path,
    csv: &str,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> anyhow::Result<()> {
    write_atomic(&sibling(out, "curve.csv"), csv)?;
    write_atomic(
        &sibling(out, "curve.svg"),
        svg(title, x_label, y_label, series),
    )?;
    Ok(())
}

/// How a model card names a file: its name alone (a run's files sit together, and the shipped
/// ones together in `policies/`), never the path of the machine that trained it.
pub fn card_file(path: &Path) -> String {
    mrta_common::files::file_name(path)
}

/// The command line as a model card records it: the program as `mrta`, and each argument that
/// is a path (it holds a `/`), or the value of `--flag=PATH`, as its file name.
pub fn card_command(argv: &[String]) -> String {
    let arg = |a: &String| match a.split_once('=') {
        Some((flag, value)) if flag.starts_with("--") && value.contains('/') => {
            format!("{flag}={}", card_file(Path::new(value)))
        }
        _ if !a.starts_with("--") && a.contains('/') => card_file(Path::new(a)),
        _ => a.clone(),
    };
    std::iter::once("mrta".to_string())
        .chain(argv.iter().skip(1).map(arg))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The model card of a trained policy file: its metadata, in this order.
#[derive(Debug)]
pub struct Card<'a> {
    /// `mrta.description`, `mrta.trained_on` (`mrta.name` is the written file's name, as
    /// `mrta policy resize` and `average` name theirs).
    pub description: String,
    pub trained_on: String,
    /// `mrta.train.command`, `mrta.train.method`.
    pub command: &'a str,
    pub method: &'static str,
    /// Further `mrta.train.KEY` entries of the method.
    pub train: Vec<(&'static str, String)>,
    /// `mrta.train.seconds`.
    pub seconds: f64,
}

/// Writes `model` as the policy file `out` with its model card `card`, after a held-out
/// evaluation of `eval` scenarios (0: none) of the run `c` beside the expert and Feas-Rnd, whose
/// results join the card (`mrta.train.held_out`).
pub fn write_policy(
    mut model: ModelProto,
    card: &Card<'_>,
    c: &TrainConfig,
    out: &Path,
    eval: usize,
) -> anyhow::Result<Vec<Stats>> {
    let name = mrta_common::files::file_stem(out);
    set_meta(&mut model, "mrta.name", name.as_deref().unwrap_or("policy"));
    set_meta(&mut model, "mrta.description", &card.description);
    set_meta(&mut model, "mrta.trained_on", &card.trained_on);
    set_meta(&mut model, "mrta.train.command", card.command);
    set_meta(&mut model, "mrta.train.method", card.method);
    for (key, value) in &card.train {
        set_meta(&mut model, &format!("mrta.train.{key}"), value);
    }
    set_meta(
        &mut model,
        "mrta.train.seconds",
        &format!("{:.0}", card.seconds),
    );
    // The evaluation runs the file as a policy: a temporary copy, removed on every path.
    let tmp = sibling(out, "eval.onnx");
    write_atomic(&tmp, encode(&model))?;
    let evaluation = held_out_evaluation(&tmp, c, out, eval);
    std::fs::remove_file(&tmp).ok();
    let evaluation = evaluation?;
    if !evaluation.is_empty() {
        let held_out = serde_json::to_string(&evaluation)?;
        set_meta(&mut model, "mrta.train.held_out", &held_out);
    }
    write_atomic(out, encode(&model))?;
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
        ours.policy = card_file(out);
        evaluation.push(ours);
        evaluation.push(evaluate("expert", &held_out, 0)?);
        evaluation.push(evaluate("feas-rnd", &held_out, 0)?);
        for s in &evaluation {
            eprintln!("  {s}");
        }
    }
    Ok(evaluation)
}

#[cfg(test)]
mod card_tests {
    use super::*;

    #[test]
    fn cards_name_files_not_the_trainers_paths() {
        let argv: Vec<String> = [
            "/work/main/target/release/mrta",
            "train",
            "--method",
            "ppo",
            "--init",
            "/tmp/tr/capam-imitation-50x6.ckpt",
            "--out=/tmp/ppo4/capam-ppo-50x6.onnx",
            "--lr",
            "3e-5",
        ]
        .map(String::from)
        .to_vec();
        assert_eq!(
            card_command(&argv),
            "mrta train --method ppo --init capam-imitation-50x6.ckpt \
             --out=capam-ppo-50x6.onnx --lr 3e-5"
        );
        assert_eq!(card_file(Path::new("/a/b/c.onnx")), "c.onnx");
        assert_eq!(card_file(Path::new("c.onnx")), "c.onnx");
    }
}
