//! Failures of a swarm run with real processes: a robot killed mid-run, a launcher killed by
//! SIGKILL, garbage on the run's keys. Each ends cleanly, says what happened, and leaves no
//! process behind.

mod support;

use std::process::{Command, Stdio};
use std::time::Duration;

use mrta_common::decision::BuiltinPolicy;
use mrta_common::preset::Preset;
use mrta_common::world::Action;
use mrta_launch::swarm::{free_port, run_swarm, SwarmOptions};
use mrta_swarm::wire::{self, Msg, WIRE_VERSION};
use support::*;

/// The local engine on `scenario` with `result`'s failures given back as `{robot, event}`: its
/// result, after checking that its decision log and failures are `result`'s, bit for bit.
fn replays_on_the_local_engine(
    scenario: &mrta_common::Scenario,
    result: &mrta_common::result::RunResult,
    seed: u64,
    tag: &str,
) -> mrta_common::result::RunResult {
    let mut replay = scenario.clone();
    replay.failures = result
        .failures
        .iter()
        .map(|f| mrta_common::scenario::FailureSpec {
            robot: f.robot,
            time: None,
            event: Some(f.event),
        })
        .collect();
    let (local, _) = mrta_launch::run::run_local(&replay, BuiltinPolicy::Expert, seed);
    assert_same_log(&result.decisions, &local.decisions, tag);
    assert_eq!(result.failures, local.failures, "{tag}: the same failures");
    local
}

/// A robot-node killed from outside (SIGKILL, at moments nobody scheduled): the run goes on and
/// succeeds, its result lists the failure with the event index at which the world applied it,
/// and the local engine given exactly that list (`{robot, event}`) reproduces the decision log
/// bit for bit. Several moments, both presets, two sizes; no process is left.
#[test]
fn a_robot_killed_mid_run_fails_and_the_run_goes_on() {
    let mut cases = 0;
    for (preset, tasks, robots) in [
        (Preset::Bigcam, 50, 6),
        (Preset::Capamtd, 50, 8),
        (Preset::Bigcam, 100, 12),
        (Preset::Capamtd, 100, 12),
    ] {
        for (victim, after) in [(3, 1), (0, 7), (robots - 1, 20), (2, 45)] {
            let seed = 6;
            let scenario = preset.generate(tasks, robots, seed);
            let tag = format!("kill-{preset:?}-{tasks}x{robots}-{victim}-{after}");
            let run_id = unique_run_id(&tag);
            let port = free_port().expect("port");
            let opts = SwarmOptions {
                // SIGKILL the victim once the world reports `after` events done.
                kill_robot_at: Some((victim, after)),
                ..options(&run_id, port)
            };
            let run = run_swarm(&scenario, "expert", seed, &opts)
                .unwrap_or_else(|e| panic!("{tag}: the run goes on: {e:#}"));
            let result = run.result;
            let listed: Vec<_> = result
                .failures
                .iter()
                .filter(|f| f.time.is_some())
                .collect();
            assert_eq!(listed.len(), 1, "{tag}: one failure: {:?}", result.failures);
            assert_eq!(listed[0].robot, victim, "{tag}");
            assert!(
                listed[0].event >= after,
                "{tag}: after the kill: {:?}",
                listed[0]
            );
            replays_on_the_local_engine(&scenario, &result, seed, &tag);
            assert_eq!(
                processes_with(&run_id),
                Vec::<u32>::new(),
                "{tag}: processes left"
            );
            cases += 1;
        }
    }
    assert_eq!(cases, 16);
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

/// A key nobody in the run has: what a session outside the run can seal with.
fn outsider() -> wire::Auth {
    wire::Auth::new(wire::RunKey([0x5a; 32]), "outsider")
}

/// Bytes that are not a message of this build, and one that is not for its receiver.
fn garbage() -> Vec<Vec<u8>> {
    // Well formed, but no robot keeps a snapshot of event 1_000_000.
    let call = wire::encode(
        &outsider(),
        &Msg::Call {
            index: 0,
            robot: 0,
            snapshot: 1_000_000,
            events: vec![(0, 5)],
        },
    );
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

/// Garbage on every key of the run (truncated, foreign-version, unsealed and mis-sealed
/// messages, and a choice for no event), sent at an exact point: while the world holds event 20
/// (the hidden drill hold), from the test's own zenoh client of the run's router. Nothing
/// crashes, nothing is applied: once the hold ends (a robot killed, as the exact-kill drill
/// does) the run goes on, and its result replays on the local engine bit for bit.
#[test]
fn malformed_and_foreign_version_messages_on_the_run_keys_crash_nothing() {
    use mrta_launch::swarm::{HoldHook, Victim};
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    let scenario = Preset::Capamtd.generate(100, 10, 8);
    let robots = scenario.robots.count;
    let run_id = unique_run_id("garbage");
    let port = free_port().expect("port");
    let sent = Arc::new(AtomicBool::new(false));
    let hook = {
        let (run_id, sent) = (run_id.clone(), sent.clone());
        move |event: u64| {
            assert_eq!(event, 20);
            let rt = tokio::runtime::Builder::new_multi_thread()
                .worker_threads(1)
                .enable_all()
                .build()
                .expect("runtime");
            let world_up = rt.block_on(async {
                let mut config = zenoh::Config::default();
                config.insert_json5("mode", "\"client\"").expect("mode");
                config
                    .insert_json5("scouting/multicast/enabled", "false")
                    .expect("scouting");
                config
                    .insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
                    .expect("endpoint");
                let session = zenoh::open(config).await.expect("test session");
                let mut keys: Vec<String> = (0..robots)
                    .map(|k| format!("mrta/{run_id}/robot/{k}"))
                    .collect();
                keys.push(format!("mrta/{run_id}/world"));
                let choice = wire::encode(
                    &outsider(),
                    &Msg::Choice {
                        index: u64::MAX,
                        robot: 0,
                        action: Action::Retire,
                        seconds: 0.0,
                        fallback: false,
                    },
                );
                for key in &keys {
                    for bytes in garbage() {
                        session.put(key.clone(), bytes).await.expect("put garbage");
                    }
                }
                session
                    .put(format!("mrta/{run_id}/world"), choice)
                    .await
                    .expect("put a choice of no event");
                // A moment for the garbage to arrive while the world still holds the event.
                tokio::time::sleep(Duration::from_millis(300)).await;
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
            sent.store(world_up, Ordering::SeqCst);
        }
    };
    let opts = SwarmOptions {
        kill_at_hold: Some((20, Victim::Robot(3))),
        at_hold: Some(HoldHook(Arc::new(hook))),
        ..options(&run_id, port)
    };
    let run = run_swarm(&scenario, "expert", 8, &opts).expect("the run finishes");
    assert!(
        sent.load(Ordering::SeqCst),
        "the garbage went out while the world held event 20, and the world was up"
    );
    assert!(
        run.stats.world_refused > 0,
        "the world refused the garbage on its key: {:?}",
        run.stats.world_refused
    );
    let f: Vec<_> = run.result.failures.iter().collect();
    assert_eq!(f.len(), 1, "{f:?}");
    assert_eq!(f[0].robot, 3);
    replays_on_the_local_engine(&scenario, &run.result, 8, "after garbage");
    assert_eq!(
        processes_with(&run_id),
        Vec::<u32>::new(),
        "processes left behind"
    );
}

/// The handshake before event 0: a robot-node started with another seed, or with another
/// scenario, is refused by the world before the run starts, with an error that names the robot
/// and what differs; no result file is written, and every process exits.
#[test]
fn a_robot_of_another_seed_or_scenario_is_refused_before_event_0() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = |name: &str| dir.path().join(name).to_str().expect("utf-8").to_string();
    let scenario = path("s.json");
    let other = path("other.json");
    std::fs::write(&scenario, Preset::Bigcam.generate(10, 2, 1).to_json()).expect("scenario");
    std::fs::write(&other, Preset::Bigcam.generate(10, 2, 2).to_json()).expect("scenario");
    let key = path("key");
    ok(
        &wait_bounded(mrta(["key", "--out", &key]), Duration::from_secs(10), "key"),
        "mrta key",
    );
    for (tag, robot_scenario, robot_seed, says) in [
        ("seed", &scenario, "2", "its seed is 2, this run's 1"),
        ("scenario", &other, "1", "its scenario has SHA-256"),
    ] {
        let run_id = unique_run_id(&format!("handshake-{tag}"));
        let endpoint = format!("tcp/127.0.0.1:{}", free_port().expect("port"));
        let out = path(&format!("{tag}-result.json"));
        let common = |s: &str, seed: &str| -> Vec<String> {
            [
                "--scenario",
                s,
                "--run-id",
                &run_id,
                "--key-file",
                &key,
                "--seed",
                seed,
            ]
            .iter()
            .map(|a| a.to_string())
            .collect()
        };
        let mut world_args = vec!["world-sim".to_string(), "--listen".into(), endpoint.clone()];
        world_args.extend(common(&scenario, "1"));
        world_args.extend([
            "--out".to_string(),
            out.clone(),
            "--startup-timeout".into(),
            "30".into(),
        ]);
        let world = mrta(&world_args);
        let robot = |k: &str, s: &str, seed: &str| {
            let mut args = vec![
                "robot-node".to_string(),
                "--robot".into(),
                k.into(),
                "--connect".into(),
                endpoint.clone(),
                "--timeout".into(),
                "5".into(),
            ];
            args.extend(common(s, seed));
            mrta(&args)
        };
        let r0 = robot("0", &scenario, "1");
        let r1 = robot("1", robot_scenario, robot_seed);
        let limit = Duration::from_secs(60);
        let w = wait_bounded(world, limit, "world-sim");
        let err = String::from_utf8_lossy(&w.stderr).into_owned();
        assert!(!w.status.success(), "{tag}: the world refuses the run");
        assert!(
            err.contains("robot 1 does not belong to this run") && err.contains(says),
            "{tag}: the error names the robot and what differs: {err}"
        );
        assert!(
            !std::path::Path::new(&out).exists(),
            "{tag}: no result file"
        );
        // Each robot exits: told Stop, or on the world's token going, or (one that joined
        // after the world left) for want of a world within its timeout.
        for (k, r) in [(0, r0), (1, r1)] {
            let _ = wait_bounded(r, limit, &format!("{tag}: robot-node {k}"));
        }
        assert_eq!(
            processes_with(&run_id),
            Vec::<u32>::new(),
            "{tag}: processes left"
        );
    }
}

/// A world-sim killed mid-run: `mrta run` exits 1 with a message that says so and writes no
/// result (the launcher's drill); and, with processes started by hand, every robot-node exits
/// on its own within 5 s (it sees the world's liveliness token go), leaving no process.
#[test]
fn a_world_sim_killed_mid_run_ends_every_robot_node() {
    let scenario = Preset::Bigcam.generate(100, 12, 3);
    let run_id = unique_run_id("world-killed");
    let port = free_port().expect("port");
    let opts = SwarmOptions {
        kill_world_at: Some(30),
        ..options(&run_id, port)
    };
    let err = run_swarm(&scenario, "expert", 3, &opts).expect_err("the run fails");
    assert!(format!("{err:#}").contains("world-sim"), "{err:#}");
    assert_eq!(processes_with(&run_id), Vec::<u32>::new(), "processes left");
    let run_dir = std::env::temp_dir().join(format!("mrta-swarm-{run_id}"));
    assert!(
        !run_dir.exists(),
        "the run directory {} is removed",
        run_dir.display()
    );

    // By hand: the robots are nobody's children but their own.
    let dir = tempfile::tempdir().expect("temp dir");
    let path = |name: &str| dir.path().join(name).to_str().expect("utf-8").to_string();
    let file = path("s.json");
    std::fs::write(&file, scenario.to_json()).expect("scenario");
    let key = path("key");
    ok(
        &wait_bounded(mrta(["key", "--out", &key]), Duration::from_secs(10), "key"),
        "mrta key",
    );
    let run_id = unique_run_id("world-killed-by-hand");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port().expect("port"));
    let common = ["--scenario", &file, "--run-id", &run_id, "--key-file", &key];
    let mut world = Command::new(MRTA)
        .args([
            "world-sim",
            "--status",
            "--listen",
            &endpoint,
            "--out",
            &path("r.json"),
        ])
        .args(common)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("world-sim starts");
    let robots: Vec<_> = (0..12)
        .map(|k| {
            let k = k.to_string();
            mrta(
                ["robot-node", "--robot", &k, "--connect", &endpoint]
                    .into_iter()
                    .chain(common),
            )
        })
        .collect();
    // Read the world's status until 30 events are done, then SIGKILL it.
    let stdout = world.stdout.take().expect("status pipe");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        use std::io::BufRead;
        for line in std::io::BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
        {
            let done = line
                .strip_prefix("progress ")
                .and_then(|r| r.split(' ').next())
                .and_then(|n| n.parse::<u64>().ok());
            if done.is_some_and(|n| n >= 30) {
                let _ = tx.send(());
                return;
            }
        }
    });
    rx.recv_timeout(Duration::from_secs(60))
        .expect("30 events within 60 s");
    world.kill().expect("SIGKILL the world-sim");
    let _ = world.wait();
    let killed = std::time::Instant::now();
    for (k, r) in robots.into_iter().enumerate() {
        let out = wait_bounded(r, Duration::from_secs(5), &format!("robot-node {k}"));
        assert!(!out.status.success(), "robot-node {k} reports the loss");
    }
    let took = killed.elapsed();
    assert!(took < Duration::from_secs(5), "the robots took {took:?}");
    assert!(!dir.path().join("r.json").exists(), "no result file");
    assert_eq!(processes_with(&run_id), Vec::<u32>::new(), "processes left");
}

/// A robot that stops answering (SIGSTOP: its TCP link stays open) is declared failed once
/// zenoh's lease runs out (`--lease`, 1 s here), then handled like any lost robot: the run goes
/// on, and its result replays on the local engine. The launcher SIGKILLs the robot the world
/// declared failed (fencing it); no process is left.
#[test]
fn a_robot_that_stops_answering_is_declared_failed_after_the_lease() {
    for preset in [Preset::Bigcam, Preset::Capamtd] {
        let scenario = preset.generate(50, 6, 4);
        let tag = format!("sigstop-{preset:?}");
        let run_id = unique_run_id(&tag);
        let port = free_port().expect("port");
        let mut opts = SwarmOptions {
            stop_robot_at: Some((2, 10)),
            ..options(&run_id, port)
        };
        opts.zenoh.lease = Some(1.0);
        let started = std::time::Instant::now();
        let run = run_swarm(&scenario, "expert", 4, &opts)
            .unwrap_or_else(|e| panic!("{tag}: the run goes on: {e:#}"));
        eprintln!(
            "{tag}: {:.2} s with a stopped robot and a 1 s lease",
            started.elapsed().as_secs_f64()
        );
        let f: Vec<_> = run
            .result
            .failures
            .iter()
            .filter(|f| f.time.is_some())
            .collect();
        assert_eq!(f.len(), 1, "{tag}: {:?}", run.result.failures);
        assert_eq!(f[0].robot, 2);
        replays_on_the_local_engine(&scenario, &run.result, 4, &tag);
        assert_eq!(
            processes_with(&run_id),
            Vec::<u32>::new(),
            "{tag}: processes left"
        );
    }
}

/// A hung robot that wakes up after the world declared it failed (SIGSTOP, the lease runs out,
/// then SIGCONT instead of the launcher's SIGKILL) takes no further part: it exits on its own
/// while the run goes on, and the result is the same as if it had been killed (it replays on
/// the local engine).
#[test]
fn a_hung_robot_that_wakes_up_takes_no_part_and_exits() {
    let scenario = Preset::Bigcam.generate(50, 6, 5);
    let tag = "wake-after-failure";
    let run_id = unique_run_id(tag);
    let port = free_port().expect("port");
    let mut opts = SwarmOptions {
        stop_robot_at: Some((2, 10)),
        wake_failed: true,
        timeout: 10.0,
        ..options(&run_id, port)
    };
    opts.zenoh.lease = Some(1.0);
    let run = run_swarm(&scenario, "expert", 5, &opts)
        .unwrap_or_else(|e| panic!("{tag}: the run goes on: {e:#}"));
    eprintln!(
        "{tag}: fenced {} time(s), robot 2 {:?}, world refused {}",
        run.stats.fenced, run.robot_exits[2], run.stats.world_refused
    );
    assert_eq!(run.result.failures.len(), 1, "{:?}", run.result.failures);
    assert_eq!(run.result.failures[0].robot, 2);
    replays_on_the_local_engine(&scenario, &run.result, 5, tag);
    let exit = run.robot_exits[2].clone().expect("robot 2 was reaped");
    assert!(
        !exit.contains("signal"),
        "{tag}: robot 2 exited on its own, not killed: {exit}"
    );
    // On this one host the robot's link was closed by the lease: it wakes up to find the
    // world gone from its view and exits (status 1). A robot that gets back in (a reconnect
    // across hosts) is fenced by the world instead (`fenced` in the stats).
    assert_eq!(
        processes_with(&run_id),
        Vec::<u32>::new(),
        "{tag}: processes left"
    );
}

/// A robot whose liveliness token reaches the world before its Bye (through a router the two
/// travel apart; the drill withdraws the token, then says Bye half a second later) is not
/// taken for gone without its report: the run succeeds with every robot's report and the
/// expert's decision log. (Before the fix the world settled such a robot on its token, ended,
/// refused the late Bye and failed for want of its report: CI, stop 27.)
#[test]
fn a_bye_that_comes_after_the_token_is_gone_still_counts() {
    let scenario = Preset::Bigcam.generate(30, 4, 8);
    let tag = "late-bye";
    let run_id = unique_run_id(tag);
    let port = free_port().expect("port");
    let opts = SwarmOptions {
        late_bye: Some(1),
        ..options(&run_id, port)
    };
    let run = run_swarm(&scenario, "expert", 8, &opts)
        .unwrap_or_else(|e| panic!("{tag}: the run succeeds: {e:#}"));
    assert!(
        run.stats.robots.iter().all(Option::is_some),
        "{tag}: every robot's measurements came with its Bye"
    );
    assert!(run.result.failures.is_empty(), "{:?}", run.result.failures);
    let (local, _) = mrta_launch::run::run_local(&scenario, BuiltinPolicy::Expert, 8);
    assert_same_log(&run.result.decisions, &local.decisions, tag);
    assert_eq!(
        processes_with(&run_id),
        Vec::<u32>::new(),
        "{tag}: processes left"
    );
}

/// Kills at exact points of the protocol (the world holds event N and the launcher SIGKILLs its
/// decider before its choice, or a holder the decider waits for): the decider's failure comes
/// just before decision N (its event is taken back), a holder's just before N + 1 (the world
/// answers for it); each result replays on the local engine bit for bit.
#[test]
fn exact_kills_of_the_decider_and_of_a_holder_replay_on_the_local_engine() {
    use mrta_launch::swarm::Victim;
    for preset in [Preset::Bigcam, Preset::Capamtd] {
        for (event, victim) in [
            (0, Victim::Decider),
            (9, Victim::Decider),
            (30, Victim::Decider),
            (10, Victim::Holder),
            (31, Victim::Holder),
        ] {
            let scenario = preset.generate(60, 8, 5);
            let tag = format!("hold-{preset:?}-{event}-{victim:?}");
            let run_id = unique_run_id(&tag);
            let port = free_port().expect("port");
            let opts = SwarmOptions {
                kill_at_hold: Some((event, victim)),
                ..options(&run_id, port)
            };
            let run = run_swarm(&scenario, "expert", 5, &opts)
                .unwrap_or_else(|e| panic!("{tag}: the run goes on: {e:#}"));
            let f: Vec<_> = run
                .result
                .failures
                .iter()
                .filter(|f| f.time.is_some())
                .collect();
            assert_eq!(f.len(), 1, "{tag}: {:?}", run.result.failures);
            let expected = match victim {
                Victim::Decider => event,
                _ => event + 1,
            };
            assert_eq!(
                f[0].event, expected,
                "{tag}: the failure's place: {:?}",
                f[0]
            );
            let local = replays_on_the_local_engine(&scenario, &run.result, 5, &tag);
            if victim == Victim::Decider {
                // The robot that decided event N in the replay is not the one killed.
                assert_ne!(local.decisions[event as usize].robot, f[0].robot, "{tag}");
            }
            assert_eq!(
                processes_with(&run_id),
                Vec::<u32>::new(),
                "{tag}: processes left"
            );
        }
    }
}
