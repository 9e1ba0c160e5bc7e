//! The swarm engine with real processes against the local engine: equal decision logs and result
//! files on both presets and on two swarms at once. Each test has its own port and run id (the
//! launcher picks a free port and a unique id unless told), multicast scouting is off, every wait
//! is bounded, and no process of a run outlives it.

mod support;

use std::path::{Path, PathBuf};
use std::process::Child;

use support::*;

/// The result file of one engine's run of a preset scenario.
fn result_path(dir: &Path, engine: &str, preset: &str, tasks: &str, seed: &str) -> PathBuf {
    dir.join(format!("{engine}-{preset}-{tasks}-{seed}.json"))
}

/// Starts `mrta run --engine ENGINE` on a preset scenario, writing `result_path`.
fn run_engine(
    dir: &Path,
    engine: &str,
    preset: &str,
    tasks: &str,
    robots: &str,
    seed: &str,
) -> Child {
    let out = result_path(dir, engine, preset, tasks, seed);
    mrta_run(&[
        "--engine",
        engine,
        "--preset",
        preset,
        "--tasks",
        tasks,
        "--robots",
        robots,
        "--seed",
        seed,
        "--out",
        out.to_str().expect("utf-8"),
        "--quiet",
    ])
}

fn swarm_and_local(dir: &Path, preset: &str, tasks: &str, robots: &str, seed: &str) -> Child {
    run_engine(dir, "swarm", preset, tasks, robots, seed)
}

fn check_against_local(dir: &Path, preset: &str, tasks: &str, robots: &str, seed: &str) {
    let what = format!("{preset} {tasks}x{robots} seed {seed}");
    let a = result_path(dir, "swarm", preset, tasks, seed);
    let b = result_path(dir, "local", preset, tasks, seed);
    let local = run_engine(dir, "local", preset, tasks, robots, seed);
    ok(&wait_bounded(local, RUN_LIMIT, "local run"), "local run");
    let (sa, sb) = (read_result(&a), read_result(&b));
    assert_same_log(&sa.decisions, &sb.decisions, &what);
    assert_eq!(sa.produced_by.engine, "swarm");
    let text_a = std::fs::read_to_string(&a).expect("a");
    let text_b = std::fs::read_to_string(&b).expect("b");
    assert_eq!(
        text_a.replace("\"engine\": \"swarm\"", "\"engine\": \"local\""),
        text_b,
        "{what}: the result files differ beyond the engine's name"
    );
}

#[test]
fn swarm_decision_log_equals_local_for_both_presets_and_at_100x12() {
    let dir = tempfile::tempdir().expect("temp dir");
    for (preset, tasks, robots, seed) in [
        ("bigcam", "50", "6", "1"),
        ("capamtd", "50", "6", "2"),
        ("capamtd", "100", "12", "3"),
    ] {
        let swarm = swarm_and_local(dir.path(), preset, tasks, robots, seed);
        ok(&wait_bounded(swarm, RUN_LIMIT, "swarm run"), "swarm run");
        check_against_local(dir.path(), preset, tasks, robots, seed);
    }
}

#[test]
fn two_swarms_at_once_both_finish_each_equal_to_its_local_run() {
    let dir = tempfile::tempdir().expect("temp dir");
    let runs = [("bigcam", "100", "12", "4"), ("capamtd", "100", "12", "5")];
    let children: Vec<Child> = runs
        .iter()
        .map(|&(p, t, r, s)| swarm_and_local(dir.path(), p, t, r, s))
        .collect();
    for child in children {
        ok(&wait_bounded(child, RUN_LIMIT, "swarm run"), "swarm run");
    }
    for (p, t, r, s) in runs {
        check_against_local(dir.path(), p, t, r, s);
    }
}

/// SPEC 7.1, 7.2 on real processes: generated mixed-fleet and online scenarios of both presets
/// give the local engine's result file (each robot-node learns a task from the world's
/// announcement at its release).
#[test]
fn mixed_fleets_and_online_tasks_equal_the_local_engine() {
    let dir = tempfile::tempdir().expect("tempdir");
    let fleet = "2:speed=0.02,capacity=3,max_range=3;2;2:speed=0.007,capacity=9";
    for preset in ["bigcam", "capamtd"] {
        for (tag, extra) in [
            ("online", vec!["--online", "0.5"]),
            ("mixed", vec!["--fleet", fleet]),
            ("both", vec!["--online", "0.3", "--fleet", fleet]),
        ] {
            let mut args = vec!["--preset", preset, "--tasks", "50", "--seed", "4"];
            args.extend(extra);
            let tag = format!("{preset}-{tag}");
            let result = swarm_equals_local(dir.path(), &tag, &args);
            assert_eq!(result.produced_by.policies.len(), 6, "{tag}: 6 robots");
        }
    }
    // The shipped learned policies (an incentive and a direct one) on the robots' copy: their
    // features never read a task before its announcement.
    for policy in ["bigcam-ppo-50x6", "capam-ppo-50x6"] {
        let file = format!("{}/../policies/{policy}.onnx", env!("CARGO_MANIFEST_DIR"));
        let args = [
            "--preset", "capamtd", "--tasks", "50", "--seed", "5", "--online", "0.5", "--fleet",
            fleet, "--policy", &file,
        ];
        let result = swarm_equals_local(dir.path(), &format!("{policy}-both"), &args);
        assert!(
            result.produced_by.policies[0].starts_with(&format!("onnx:{}", &policy[..10])),
            "{policy}: {:?}",
            result.produced_by.policies
        );
    }
}

/// SPEC 7.3 on real processes: robots fail as the scenario schedules (by time and by event
/// index, one before the first decision), each robot-node crashes for real (SIGKILL, no
/// goodbye) at that point of the event order, the world goes on once its liveliness token is
/// gone, and the result file, failures included, equals the local engine's, on both presets.
#[test]
fn scheduled_failures_crash_real_robot_nodes_and_equal_the_local_engine() {
    use mrta_common::scenario::FailureSpec;
    let dir = tempfile::tempdir().expect("tempdir");
    for (preset, robots) in [
        (mrta_common::preset::Preset::Bigcam, 6),
        (mrta_common::preset::Preset::Capamtd, 8),
    ] {
        let mut s = preset.generate(50, robots, 9);
        let alpha = s.alpha();
        s.failures = vec![
            FailureSpec {
                robot: 1,
                time: Some(alpha * 0.2),
                event: None,
            },
            FailureSpec {
                robot: 3,
                time: None,
                event: Some(25),
            },
            FailureSpec {
                robot: 4,
                time: None,
                event: Some(0),
            },
        ];
        let file = dir.path().join(format!("{preset:?}.json"));
        std::fs::write(&file, s.to_json()).expect("write scenario");
        let tag = format!("{preset:?}-failures");
        let result = swarm_equals_local(
            dir.path(),
            &tag,
            &["--scenario", file.to_str().expect("utf-8")],
        );
        let applied: Vec<u32> = result
            .failures
            .iter()
            .filter(|f| f.time.is_some())
            .map(|f| f.robot)
            .collect();
        assert_eq!(
            applied.len(),
            3,
            "{tag}: every failure applied: {:?}",
            result.failures
        );
    }
}
