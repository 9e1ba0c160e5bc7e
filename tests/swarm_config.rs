//! The swarm's configuration: the zenoh config file reaches every child (a harmless one, one the
//! router obeys, one that does not parse); and the swarm benchmark, as ignored measurements.

mod support;

use mrta_common::preset::Preset;
use mrta_launch::bench::swarm::{bench, bench_table};
use mrta_launch::swarm::SwarmOptions;
use support::*;

#[test]
fn mrta_run_passes_the_zenoh_config_file_to_its_children() {
    let dir = tempfile::tempdir().expect("temp dir");
    // A harmless config: the run equals the local engine's.
    let plain = dir.path().join("plain.json5");
    std::fs::write(
        &plain,
        "{ scouting: { multicast: { enabled: false }, delay: 0 } }\n",
    )
    .expect("config");
    let args = bigcam_50x6("1");
    let swarm = run_to_file(
        dir.path(),
        "swarm",
        "zenoh-config",
        &[
            &args[..],
            &["--zenoh-config", plain.to_str().expect("utf-8")],
        ]
        .concat(),
    );
    let local = run_to_file(dir.path(), "local", "zenoh-config", &args);
    assert_same_log(
        &read_result(&swarm).decisions,
        &read_result(&local).decisions,
        "with --zenoh-config",
    );
    // A config the world-sim's router obeys: at most 2 sessions, so not all 6 robots get in.
    // The run fails, which shows the file reached the children; none of them is left.
    let tight = dir.path().join("two-sessions.json5");
    std::fs::write(
        &tight,
        "{ transport: { unicast: { max_sessions: 2 } }, scouting: { multicast: { enabled: false } } }\n",
    )
    .expect("config");
    let tight = tight.to_str().expect("utf-8");
    let mut failing = args.clone();
    failing.extend(["--engine", "swarm", "--quiet", "--zenoh-config", tight]);
    let out = wait_bounded(mrta_run(&failing), RUN_LIMIT, "swarm run, 2 sessions");
    assert!(
        !out.status.success(),
        "6 robots got through a 2-session router"
    );
    assert_eq!(
        processes_with(tight),
        Vec::<u32>::new(),
        "processes left behind"
    );
    // A config file that does not parse is refused before anything starts, naming it.
    let broken = dir.path().join("broken.json5");
    std::fs::write(&broken, "{ nope").expect("config");
    let broken = broken.to_str().expect("utf-8");
    let mut refused = args.clone();
    refused.extend(["--engine", "swarm", "--quiet", "--zenoh-config", broken]);
    let out = wait_bounded(mrta_run(&refused), RUN_LIMIT, "swarm run, broken config");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains(&format!("--zenoh-config {broken}")));
}

/// `--robot-program`: the robots start from the given program, without the `robot-node`
/// subcommand (here a script that records that it ran and starts `mrta robot-node`), and the
/// run equals the local engine's; a program that is not there is refused before anything
/// starts, and the flag is refused with the local engine.
#[test]
fn mrta_run_starts_the_robots_from_robot_program() {
    let dir = tempfile::tempdir().expect("temp dir");
    let marks = dir.path().join("marks");
    std::fs::create_dir(&marks).expect("marks dir");
    let script = dir.path().join("robot-node");
    std::fs::write(
        &script,
        format!(
            "#!/bin/sh\ntouch \"{}/$$\"\nexec \"{MRTA}\" robot-node \"$@\"\n",
            marks.display()
        ),
    )
    .expect("script");
    let mut perms = std::fs::metadata(&script).expect("meta").permissions();
    std::os::unix::fs::PermissionsExt::set_mode(&mut perms, 0o755);
    std::fs::set_permissions(&script, perms).expect("chmod");
    let program = script.to_str().expect("utf-8");
    let args = bigcam_50x6("2");
    let swarm = run_to_file(
        dir.path(),
        "swarm",
        "robot-program",
        &[&args[..], &["--robot-program", program]].concat(),
    );
    let local = run_to_file(dir.path(), "local", "robot-program", &args);
    assert_same_log(
        &read_result(&swarm).decisions,
        &read_result(&local).decisions,
        "with --robot-program",
    );
    let started = std::fs::read_dir(&marks).expect("marks").count();
    assert_eq!(started, 6, "robots started from --robot-program");
    let missing = dir.path().join("no-such-robot-node");
    let missing = missing.to_str().expect("utf-8");
    for (engine, file, says) in [
        ("swarm", missing, "no such file"),
        ("local", program, "apply to --engine swarm only"),
    ] {
        let mut refused = args.clone();
        refused.extend(["--engine", engine, "--quiet", "--robot-program", file]);
        let out = wait_bounded(mrta_run(&refused), RUN_LIMIT, "refused --robot-program");
        assert!(!out.status.success(), "{engine}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("--robot-program") && err.contains(says),
            "{engine}: {err}"
        );
    }
}

/// `cargo test --release -p mrta-launch --test swarm_config -- --ignored --nocapture measure`
#[test]
#[ignore = "a measurement, not a test: prints the swarm benchmark"]
fn measure_swarm_against_local() {
    let sizes = [(50, 6), (100, 12), (250, 30), (500, 120)];
    let opts = SwarmOptions {
        program: Some(MRTA.into()),
        ..SwarmOptions::default()
    };
    for preset in [Preset::Bigcam, Preset::Capamtd] {
        let rows = bench(preset, &sizes, 0, 3, "expert", &opts).expect("bench");
        println!("{}", bench_table(&rows));
    }
}

/// `cargo test --release -p mrta-launch --test swarm_config -- --ignored --nocapture measure_onnx`:
/// the same with the shipped expert-incentive file (robot-node RSS with a tract plan loaded).
#[test]
#[ignore = "a measurement, not a test: prints the swarm benchmark with an ONNX policy"]
fn measure_onnx_swarm_against_local() {
    let sizes = [(50, 6), (100, 12), (250, 30)];
    let opts = SwarmOptions {
        program: Some(MRTA.into()),
        ..SwarmOptions::default()
    };
    let rows = bench(Preset::Bigcam, &sizes, 0, 3, EXPERT_ONNX, &opts).expect("bench");
    println!("{}", bench_table(&rows));
}
