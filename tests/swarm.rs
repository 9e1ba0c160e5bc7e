//! The swarm engine with real processes: a world-sim and one robot-node per robot over zenoh,
//! against the local engine. Each test has its own port and run id (the launcher picks a free
//! port and a unique id unless told), multicast scouting is off, every wait is bounded, and no
//! process of a run outlives it.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use mrta_common::decision::BuiltinPolicy;
use mrta_common::preset::Preset;
use mrta_common::result::{Decision, RunResult};
use mrta_common::wire::{self, Msg, WIRE_VERSION};
use mrta_common::world::Action;
use mrta_launch::swarm::{free_port, run_swarm, SwarmOptions};

const MRTA: &str = env!("CARGO_BIN_EXE_mrta");
/// Bound of one `mrta run` in these tests.
const RUN_LIMIT: Duration = Duration::from_secs(180);

/// Waits for a child at most `limit`; kills it (and so, through their lifelines, its own
/// children) if it takes longer.
fn wait_bounded(child: Child, limit: Duration, what: &str) -> Output {
    let pid = child.id();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    match rx.recv_timeout(limit) {
        Ok(out) => out.expect("wait for mrta"),
        Err(_) => {
            let _ = Command::new("kill").args(["-9", &pid.to_string()]).status();
            panic!("{what} did not finish within {limit:?}");
        }
    }
}

fn mrta_run(args: &[&str]) -> Child {
    Command::new(MRTA)
        .arg("run")
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("mrta starts")
}

fn ok(out: &Output, what: &str) {
    assert!(
        out.status.success(),
        "{what} failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn read_result(path: &Path) -> RunResult {
    let text = std::fs::read_to_string(path).expect("result file");
    serde_json::from_str(&text).expect("result file parses")
}

/// Entry for entry, every f64 bit for bit.
fn assert_same_log(swarm: &[Decision], local: &[Decision], what: &str) {
    assert!(!local.is_empty(), "{what}: an empty log proves nothing");
    assert_eq!(swarm.len(), local.len(), "{what}: decision count");
    for (n, (a, b)) in swarm.iter().zip(local).enumerate() {
        assert_eq!(a, b, "{what}: decision {n}");
        assert_eq!(
            a.time.to_bits(),
            b.time.to_bits(),
            "{what}: decision {n} time"
        );
    }
}

/// The swarm and local result files of one scenario, by the CLI: equal decision logs, and
/// byte-identical files once the engine's name is set aside.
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

/// Pids of live processes whose command line mentions `needle`.
fn processes_with(needle: &str) -> Vec<u32> {
    let mut pids = Vec::new();
    for entry in std::fs::read_dir("/proc").expect("/proc").flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        if String::from_utf8_lossy(&cmdline).contains(needle) && pid != std::process::id() {
            pids.push(pid);
        }
    }
    pids
}

fn unique_run_id(tag: &str) -> String {
    format!(
        "test-{tag}-{}-{}",
        std::process::id(),
        free_port().expect("port")
    )
}

fn options(run_id: &str, port: u16) -> SwarmOptions {
    SwarmOptions {
        program: Some(MRTA.into()),
        run_id: Some(run_id.to_string()),
        endpoint: Some(format!("tcp/127.0.0.1:{port}")),
        timeout: 20.0,
        startup_timeout: 60.0,
        ..SwarmOptions::default()
    }
}

#[test]
fn a_robot_killed_mid_run_fails_the_run_naming_it_and_leaves_no_process() {
    let scenario = Preset::Bigcam.generate(100, 12, 6);
    let run_id = unique_run_id("kill");
    let port = free_port().expect("port");
    let opts = SwarmOptions {
        // SIGKILL robot 3 once the world reports 20 events done.
        kill_robot_at: Some((3, 20)),
        ..options(&run_id, port)
    };
    let err = run_swarm(&scenario, "expert", 6, &opts).expect_err("the run must fail");
    let msg = format!("{err:#}");
    assert!(
        msg.contains("robot 3 left the run"),
        "error names the robot: {msg}"
    );
    assert!(
        msg.contains("liveliness"),
        "error says how it was seen: {msg}"
    );
    assert_eq!(
        processes_with(&run_id),
        Vec::<u32>::new(),
        "processes left behind"
    );
}

#[test]
fn a_launcher_killed_by_sigkill_takes_every_child_with_it() {
    let scenario = Preset::Bigcam.generate(250, 30, 7);
    let dir = tempfile::tempdir().expect("temp dir");
    let file = dir.path().join("scenario.json");
    std::fs::write(&file, scenario.to_json()).expect("scenario");
    let mut launcher = Command::new(MRTA)
        .args(["run", "--engine", "swarm", "--quiet", "--scenario"])
        .arg(&file)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("mrta starts");
    let children = |parent: u32| -> Vec<u32> {
        let mut out = Vec::new();
        for entry in std::fs::read_dir("/proc").expect("/proc").flatten() {
            let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
                continue;
            };
            let Ok(stat) = std::fs::read_to_string(entry.path().join("stat")) else {
                continue;
            };
            // pid (comm) state ppid ...: comm may hold spaces, so split after the last ')'.
            let ppid = stat
                .rsplit_once(')')
                .and_then(|(_, rest)| rest.split_whitespace().nth(1))
                .and_then(|p| p.parse::<u32>().ok());
            if ppid == Some(parent) {
                out.push(pid);
            }
        }
        out
    };
    // Observe (not synchronise): wait until the world-sim and all 30 robots were started.
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    let kids = loop {
        let kids = children(launcher.id());
        if kids.len() == 31 {
            break kids;
        }
        if std::time::Instant::now() > deadline {
            let _ = launcher.kill();
            panic!("the launcher did not start 31 children: {kids:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    launcher.kill().expect("SIGKILL the launcher");
    launcher.wait().expect("reap the launcher");
    // A launcher killed so cannot remove its run directory (its run id starts with its pid):
    // the test does.
    let prefix = format!("mrta-swarm-r{}-", launcher.id());
    for entry in std::fs::read_dir(std::env::temp_dir())
        .expect("temp dir")
        .flatten()
    {
        if entry.file_name().to_string_lossy().starts_with(&prefix) {
            let _ = std::fs::remove_dir_all(entry.path());
        }
    }
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    loop {
        let alive: Vec<u32> = kids
            .iter()
            .copied()
            .filter(|pid| {
                std::fs::read_to_string(format!("/proc/{pid}/stat"))
                    .ok()
                    .and_then(|s| s.rsplit_once(')').map(|(_, r)| r.trim_start().to_string()))
                    .is_some_and(|r| !r.starts_with('Z'))
            })
            .collect();
        if alive.is_empty() {
            break;
        }
        if std::time::Instant::now() > deadline {
            for pid in &alive {
                let _ = Command::new("kill").args(["-9", &pid.to_string()]).status();
            }
            panic!("children outlived their launcher: {alive:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Bytes that are not a message of this build, and one that is not for its receiver.
fn garbage() -> Vec<Vec<u8>> {
    // Well formed, but no robot keeps a snapshot of event 1_000_000.
    let call = wire::encode(&Msg::Call {
        index: 0,
        robot: 0,
        snapshot: 1_000_000,
        events: vec![(0, 5)],
    });
    let mut foreign = call.clone();
    foreign[..2].copy_from_slice(&(WIRE_VERSION + 1).to_le_bytes());
    let mut trailing = call.clone();
    trailing.push(0);
    vec![
        Vec::new(),
        vec![0xff],
        foreign,
        trailing,
        call[..call.len() - 1].to_vec(),
        [&WIRE_VERSION.to_le_bytes()[..], &[0xff; 7]].concat(),
        (0..64u8).map(|b| b.wrapping_mul(37)).collect(),
    ]
}

#[test]
fn malformed_and_foreign_version_messages_on_the_run_keys_crash_nothing() {
    // Large enough (limited range: calls and replies at most events) that the run lasts seconds
    // after its processes are up, far longer than sending the garbage takes; the test checks
    // that the run was still under way when the garbage went out.
    let scenario = Preset::Capamtd.generate(500, 60, 8);
    let robots = scenario.robots.count;
    let run_id = unique_run_id("garbage");
    let port = free_port().expect("port");
    let opts = options(&run_id, port);
    let swarm = {
        let scenario = scenario.clone();
        std::thread::spawn(move || run_swarm(&scenario, "expert", 8, &opts))
    };

    // The test's own zenoh client of the run's router.
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .expect("runtime");
    let still_running = rt.block_on(async {
        let mut config = zenoh::Config::default();
        config.insert_json5("mode", "\"client\"").expect("mode");
        config
            .insert_json5("scouting/multicast/enabled", "false")
            .expect("scouting");
        config
            .insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
            .expect("endpoint");
        config
            .insert_json5("connect/timeout_ms", "20000")
            .expect("retry");
        let session = zenoh::open(config).await.expect("test session");
        // Wait (bounded) until the world and every robot are up: the run is under way.
        let alive = session
            .liveliness()
            .declare_subscriber(format!("mrta/{run_id}/alive/**"))
            .history(true)
            .await
            .expect("liveliness subscriber");
        let mut seen = std::collections::BTreeSet::new();
        while seen.len() < robots as usize + 1 {
            let sample = tokio::time::timeout(Duration::from_secs(60), alive.recv_async())
                .await
                .expect("the run's processes come up")
                .expect("liveliness sample");
            seen.insert(sample.key_expr().as_str().to_string());
        }
        let mut keys: Vec<String> = (0..robots)
            .map(|k| format!("mrta/{run_id}/robot/{k}"))
            .collect();
        keys.push(format!("mrta/{run_id}/world"));
        let choice = wire::encode(&Msg::Choice {
            index: u64::MAX,
            robot: 0,
            action: Action::Retire,
        });
        for key in &keys {
            for bytes in garbage() {
                session.put(key.clone(), bytes).await.expect("put garbage");
            }
        }
        session
            .put(format!("mrta/{run_id}/world"), choice)
            .await
            .expect("put a choice of no event");
        // Still running after the garbage went out: otherwise this test proved nothing.
        let world = session
            .liveliness()
            .get(format!("mrta/{run_id}/alive/world"))
            .await
            .expect("liveliness query");
        let mut found = false;
        while let Ok(reply) = world.recv_async().await {
            found |= reply.result().is_ok();
        }
        let _ = session.close().await;
        found
    });
    let run = swarm
        .join()
        .expect("swarm thread")
        .expect("the run finishes");
    assert!(still_running, "the run ended before the garbage was sent");
    let policy = BuiltinPolicy::parse("expert").expect("policy");
    let (local, _) = mrta_launch::run::run_local(&scenario, policy, 8);
    assert_same_log(&run.result.decisions, &local.decisions, "after garbage");
    assert_eq!(
        processes_with(&run_id),
        Vec::<u32>::new(),
        "processes left behind"
    );
}

/// The shipped expert-incentive file (alpha 550 s: the bigcam preset's).
const EXPERT_ONNX: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../policies/expert-incentive-bigcam.onnx"
);

/// Runs `mrta run --engine ENGINE --out DIR/ENGINE-TAG.json --quiet ARGS..` to success; the
/// result file's path.
fn run_to_file(dir: &Path, engine: &str, tag: &str, args: &[&str]) -> PathBuf {
    let out = dir.join(format!("{engine}-{tag}.json"));
    let mut all = vec![
        "--engine",
        engine,
        "--out",
        out.to_str().expect("utf-8"),
        "--quiet",
    ];
    all.extend_from_slice(args);
    let what = format!("{engine} run {tag}");
    ok(&wait_bounded(mrta_run(&all), RUN_LIMIT, &what), &what);
    out
}

/// The swarm's and the local engine's result files of the same arguments: equal decision logs
/// bit for bit, and equal files (fallbacks, policy names and all) but for the engine's name.
fn swarm_equals_local(dir: &Path, tag: &str, args: &[&str]) -> RunResult {
    let swarm = run_to_file(dir, "swarm", tag, args);
    let local = run_to_file(dir, "local", tag, args);
    let (a, b) = (read_result(&swarm), read_result(&local));
    assert_same_log(&a.decisions, &b.decisions, tag);
    let text_a = std::fs::read_to_string(&swarm).expect("swarm result");
    let text_b = std::fs::read_to_string(&local).expect("local result");
    assert_eq!(
        text_a.replace("\"engine\": \"swarm\"", "\"engine\": \"local\""),
        text_b,
        "{tag}: the result files differ beyond the engine's name"
    );
    b
}

/// `mrta policy write ARGS..` to success.
fn policy_write(args: &[&str]) {
    let out = wait_bounded(
        Command::new(MRTA)
            .args(["policy", "write"])
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("mrta starts"),
        RUN_LIMIT,
        "mrta policy write",
    );
    ok(&out, "mrta policy write");
}

/// A bigcam 50x6 preset scenario drawn with `seed` (which also seeds the robots).
fn bigcam_50x6(seed: &str) -> Vec<&str> {
    vec![
        "--preset", "bigcam", "--tasks", "50", "--robots", "6", "--seed", seed,
    ]
}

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

/// `cargo test --release -p mrta-launch --test swarm -- --ignored --nocapture measure`
#[test]
#[ignore = "a measurement, not a test: prints the swarm benchmark"]
fn measure_swarm_against_local() {
    let sizes = [(50, 6), (100, 12), (250, 30), (500, 120)];
    let opts = SwarmOptions {
        program: Some(MRTA.into()),
        ..SwarmOptions::default()
    };
    for preset in [Preset::Bigcam, Preset::Capamtd] {
        let rows = mrta_launch::swarm::bench(preset, &sizes, 0, 3, "expert", &opts).expect("bench");
        println!("{}", mrta_launch::swarm::bench_table(&rows));
    }
}

/// `cargo test --release -p mrta-launch --test swarm -- --ignored --nocapture measure_onnx`:
/// the same with the shipped expert-incentive file (robot-node RSS with a tract plan loaded).
#[test]
#[ignore = "a measurement, not a test: prints the swarm benchmark with an ONNX policy"]
fn measure_onnx_swarm_against_local() {
    let sizes = [(50, 6), (100, 12), (250, 30)];
    let opts = SwarmOptions {
        program: Some(MRTA.into()),
        ..SwarmOptions::default()
    };
    let rows =
        mrta_launch::swarm::bench(Preset::Bigcam, &sizes, 0, 3, EXPERT_ONNX, &opts).expect("bench");
    println!("{}", mrta_launch::swarm::bench_table(&rows));
}
