//! `mrta train` end to end through the real binary: a short imitation run writes a policy file,
//! its checkpoint, curve and model card; the file runs in the swarm's robot-node processes and
//! gives the same decision log as the local engine; a bad --out or --resume is refused cleanly.

use std::path::Path;
use std::process::{Command, Output};

const MRTA: &str = env!("CARGO_BIN_EXE_mrta");

fn mrta(args: &[&str]) -> Output {
    Command::new(MRTA)
        .args(args)
        .output()
        .expect("the mrta binary starts")
}

fn ok(out: &Output, what: &str) {
    assert!(
        out.status.success(),
        "{what} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn decisions(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).expect("result file");
    let v: serde_json::Value = serde_json::from_str(&text).expect("JSON");
    v["decisions"].clone()
}

#[test]
fn a_short_training_run_writes_a_policy_the_swarm_runs() {
    let dir = tempfile::tempdir().expect("dir");
    let out = dir.path().join("p.onnx");
    let out_s = out.to_str().expect("utf-8");
    // Small and quick: a narrow CapAM on 3 scenarios' expert decisions.
    let train = mrta(&[
        "train",
        "--kind",
        "direct",
        "--preset",
        "bigcam",
        "--tasks",
        "20",
        "--robots",
        "3",
        "--steps",
        "30",
        "--hidden",
        "16",
        "--layers",
        "1",
        "--scenarios",
        "3",
        "--validation",
        "1",
        "--eval",
        "2",
        "--log-every",
        "10",
        "--out",
        out_s,
    ]);
    ok(&train, "mrta train");
    for ext in ["onnx", "ckpt", "curve.csv", "curve.svg"] {
        assert!(
            dir.path().join(format!("p.{ext}")).is_file(),
            "p.{ext} missing"
        );
    }
    assert!(
        !dir.path().join("p.eval.onnx").exists(),
        "temporary file left behind"
    );
    let curve = std::fs::read_to_string(dir.path().join("p.curve.csv")).expect("curve");
    assert_eq!(
        curve.lines().count(),
        1 + 4,
        "header + steps 0, 10, 20, 30:\n{curve}"
    );
    let inspect = mrta(&["policy", "inspect", out_s]);
    ok(&inspect, "mrta policy inspect");
    let card = String::from_utf8_lossy(&inspect.stdout);
    for key in [
        "mrta.train.command",
        "mrta.train.steps 30",
        "mrta.train.held_out",
        "\"expert\"",
    ] {
        assert!(card.contains(key), "model card lacks {key}:\n{card}");
    }
    // The file in every robot-node of a swarm: the same log as the local engine.
    let (a, b) = (dir.path().join("swarm.json"), dir.path().join("local.json"));
    for (engine, path) in [("swarm", &a), ("local", &b)] {
        let run = mrta(&[
            "run",
            "--engine",
            engine,
            "--preset",
            "bigcam",
            "--tasks",
            "20",
            "--robots",
            "3",
            "--seed",
            "4",
            "--policy",
            out_s,
            "--quiet",
            "--out",
            path.to_str().expect("utf-8"),
        ]);
        ok(&run, engine);
    }
    let (da, db) = (decisions(&a), decisions(&b));
    assert!(da.as_array().is_some_and(|d| !d.is_empty()), "no decisions");
    assert_eq!(da, db, "the trained file decides differently in the swarm");
}

#[test]
fn bad_training_inputs_are_refused_naming_them() {
    let dir = tempfile::tempdir().expect("dir");
    let txt = dir.path().join("p.txt");
    let bad = mrta(&[
        "train",
        "--kind",
        "incentive",
        "--out",
        txt.to_str().expect("utf-8"),
    ]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("must end in .onnx"));
    let ckpt = dir.path().join("broken.ckpt");
    std::fs::write(&ckpt, b"\x00\x01not a checkpoint").expect("write");
    let out = dir.path().join("p.onnx");
    let resumed = mrta(&[
        "train",
        "--kind",
        "incentive",
        "--resume",
        ckpt.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert_eq!(resumed.status.code(), Some(1));
    let err = String::from_utf8_lossy(&resumed.stderr);
    assert!(err.contains("broken.ckpt"), "{err}");
    assert!(!out.exists(), "a refused run wrote its output");
    // A teacher where it has no meaning, and a teacher that does not exist.
    let o = out.to_str().expect("utf-8");
    for (args, says) in [
        (
            vec!["--kind", "incentive", "--teacher", "lookahead"],
            "an incentive policy is fitted to the expert incentive",
        ),
        (
            vec![
                "--method",
                "ppo",
                "--init",
                "x.ckpt",
                "--teacher",
                "lookahead",
            ],
            "--teacher, --deviations and --follow apply to imitation only",
        ),
        (
            vec!["--kind", "direct", "--follow", "feas-rnd"],
            "are labelled by the lookahead",
        ),
        (
            vec!["--kind", "direct", "--deviations", "0.25"],
            "only from another teacher than the expert",
        ),
        (
            vec![
                "--kind",
                "direct",
                "--teacher",
                "lookahead",
                "--deviations",
                "1",
            ],
            "must be at least 0 and below 1",
        ),
        (
            vec!["--kind", "direct", "--teacher", "oracle"],
            "unknown teacher \"oracle\"",
        ),
    ] {
        let refused = mrta(&[&["train"], &args[..], &["--steps", "1", "--out", o]].concat());
        assert_eq!(
            refused.status.code().map(|c| c != 0),
            Some(true),
            "{args:?}"
        );
        let err = String::from_utf8_lossy(&refused.stderr);
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(!out.exists(), "a refused run wrote its output");
    }
}

#[test]
fn ppo_never_overwrites_its_init_checkpoint_however_spelled() {
    let dir = tempfile::tempdir().expect("dir");
    let init = dir.path().join("p.ckpt");
    std::fs::write(&init, b"the imitation run").expect("write");
    // --out p.onnx would put its checkpoint at p.ckpt: the --init file, spelled "./p.ckpt".
    let run = Command::new(MRTA)
        .current_dir(dir.path())
        .args([
            "train", "--method", "ppo", "--init", "./p.ckpt", "--out", "p.onnx",
        ])
        .output()
        .expect("the mrta binary starts");
    assert_eq!(run.status.code(), Some(1));
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("would overwrite the --init checkpoint"),
        "{err}"
    );
    assert_eq!(std::fs::read(&init).expect("read"), b"the imitation run");
}
