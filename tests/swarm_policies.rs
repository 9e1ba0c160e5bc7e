//! Every policy in the swarm: ONNX files (greedy and sampled) decide as in the local engine, and a
//! bad file fails the run naming it, before anything runs and with no process left.

mod support;

use mrta_common::preset::Preset;
use mrta_launch::swarm::{free_port, run_swarm};
use support::*;

#[test]
fn an_onnx_policy_in_the_swarm_decides_like_the_local_engine_and_the_expert() {
    let dir = tempfile::tempdir().expect("temp dir");
    let with = |policy: &str| -> Vec<String> {
        let mut v: Vec<String> = bigcam_50x6("0").iter().map(|s| s.to_string()).collect();
        v.extend(["--policy".to_string(), policy.to_string()]);
        v
    };
    let args = with(EXPERT_ONNX);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let onnx = swarm_equals_local(dir.path(), "expert-onnx", &args);
    assert_eq!(onnx.fallbacks, 0);
    assert!(
        onnx.produced_by.policies[0].starts_with("onnx:expert-incentive sha256:"),
        "{:?}",
        onnx.produced_by.policies
    );
    // The file encodes the expert, and bigcam's alpha is the file's: the expert's own log.
    let expert = read_result(&run_to_file(
        dir.path(),
        "local",
        "expert",
        &bigcam_50x6("0"),
    ));
    assert_same_log(
        &onnx.decisions,
        &expert.decisions,
        "onnx file against --policy expert",
    );

    // An expert incentive with a tiny alpha: its weights underflow to 0, so decisions fall
    // back to the expert rule and are counted; each robot-node reports its count to the world.
    let tiny = dir.path().join("tiny-alpha.onnx");
    policy_write(&[
        "--arch",
        "expert-incentive",
        "--max-range",
        "4",
        "--speed",
        "0.01",
        "--alpha",
        "0.001",
        "--out",
        tiny.to_str().expect("utf-8"),
    ]);
    let args = with(tiny.to_str().expect("utf-8"));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let fell_back = swarm_equals_local(dir.path(), "tiny-alpha", &args);
    assert!(fell_back.fallbacks > 0, "the file was meant to fall back");

    // A per-robot config: robot 1 runs the file, the others feas-rnd (seeded per robot).
    let config = dir.path().join("per-robot.json");
    std::fs::write(
        &config,
        format!(
            r#"{{"format": "mrta-policy-config/1", "default": "feas-rnd", "robots": {{"1": {EXPERT_ONNX:?}}}}}"#
        ),
    )
    .expect("config");
    let args = with(config.to_str().expect("utf-8"));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let mixed = swarm_equals_local(dir.path(), "per-robot", &args);
    assert_eq!(mixed.produced_by.policies[0], "feas-rnd");
    assert!(mixed.produced_by.policies[1].starts_with("onnx:"));
}

#[test]
fn a_sampled_onnx_policy_in_the_swarm_equals_the_local_engine_with_the_same_seed() {
    let dir = tempfile::tempdir().expect("temp dir");
    // Untrained (random) small architectures: one incentive (LogNormal draws), one direct
    // (softmax draws).
    for (arch, extra) in [("bigcam", &[][..]), ("capam", &["--heads", "2"][..])] {
        let file = dir.path().join(format!("{arch}.onnx"));
        let mut args = vec!["--arch", arch, "--hidden", "16", "--seed", "1"];
        args.extend_from_slice(extra);
        args.extend(["--out", file.to_str().expect("utf-8")]);
        policy_write(&args);
        let policy = file.to_str().expect("utf-8");
        let mut sampled = bigcam_50x6("3");
        sampled.extend(["--policy", policy, "--sample", "--epsilon", "0.5"]);
        let drawn = swarm_equals_local(dir.path(), &format!("{arch}-sampled"), &sampled);
        // The draws happened (in the swarm too, as it equals this): greedy use differs.
        let mut greedy = bigcam_50x6("3");
        greedy.extend(["--policy", policy]);
        let greedy = read_result(&run_to_file(
            dir.path(),
            "local",
            &format!("{arch}-greedy"),
            &greedy,
        ));
        assert_ne!(
            drawn.decisions, greedy.decisions,
            "{arch}: sampling changed nothing"
        );
    }
}

/// Files that read the topological task graph (`mrta.task_graph = topological`, CAPAM-TD's
/// operator): each robot-node computes the operator itself (again when a task is released
/// online), and the swarm's log equals the local engine's, where the robots share one
/// computation. The operator reaches the decisions: the same network reading the feature task
/// graph decides otherwise (shown with the incentive architecture, whose random weights vary
/// more from edge to edge than the direct one's scores).
#[test]
fn a_topological_policy_in_the_swarm_equals_the_local_engine() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scenario = dir.path().join("online.json");
    let s = scenario.to_str().expect("utf-8");
    ok(
        &mrta_bounded(&[
            "generate", "--preset", "capamtd", "--tasks", "60", "--robots", "6", "--online", "0.3",
            "--seed", "4", "--out", s,
        ]),
        "generate",
    );
    let write = |arch: &str, graph: &str| {
        let file = dir.path().join(format!("{arch}-{graph}.onnx"));
        policy_write(&[
            "--arch",
            arch,
            "--hidden",
            "16",
            "--heads",
            "2",
            "--seed",
            "2",
            "--task-graph",
            graph,
            "--out",
            file.to_str().expect("utf-8"),
        ]);
        file.to_str().expect("utf-8").to_string()
    };
    let args = |file: &str| -> Vec<String> {
        ["--scenario", s, "--policy", file, "--seed", "1"]
            .iter()
            .map(|a| a.to_string())
            .collect()
    };
    for arch in ["capam", "bigcam"] {
        let td = write(arch, "topological");
        let a = args(&td);
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        let run = swarm_equals_local(dir.path(), &format!("{arch}-td"), &a);
        assert_eq!(run.fallbacks, 0, "{arch}");
        if arch == "bigcam" {
            let feature = write(arch, "feature");
            let f = args(&feature);
            let f: Vec<&str> = f.iter().map(String::as_str).collect();
            let other = read_result(&run_to_file(dir.path(), "local", "bigcam-feature", &f));
            assert_ne!(
                run.decisions, other.decisions,
                "the topological task graph changed no decision"
            );
        }
    }
}

#[test]
fn a_bad_onnx_file_fails_the_swarm_run_naming_the_file_and_leaves_no_process() {
    let dir = tempfile::tempdir().expect("temp dir");
    let bad = dir.path().join("not-a-model.onnx");
    std::fs::write(&bad, b"this is not an ONNX model").expect("bad file");
    let bad = bad.to_str().expect("utf-8");
    // Through `mrta run`: refused before any process starts, with the local engine's message.
    let mut args = bigcam_50x6("0");
    args.extend(["--engine", "swarm", "--policy", bad, "--quiet"]);
    let out = wait_bounded(mrta_run(&args), RUN_LIMIT, "swarm run with a bad file");
    assert!(!out.status.success(), "a bad policy file was accepted");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(&format!("policy file {bad}")) && stderr.contains("ONNX"),
        "the error names the file: {stderr}"
    );
    assert_eq!(
        processes_with(bad),
        Vec::<u32>::new(),
        "processes left behind"
    );

    // Straight to the robot-nodes (as on other hosts): each refuses the file before it says it
    // is ready, so the run fails before event 0, and every process of it is gone.
    let run_id = unique_run_id("badfile");
    let opts = options(&run_id, free_port().expect("port"));
    let scenario = Preset::Bigcam.generate(50, 6, 0);
    let err = run_swarm(&scenario, bad, 0, &opts).expect_err("the run must fail");
    let msg = format!("{err:#}");
    assert!(
        msg.contains("exited before the run started"),
        "a robot-node refused: {msg}"
    );
    assert_eq!(
        processes_with(&run_id),
        Vec::<u32>::new(),
        "processes left behind"
    );
}
