//! The swarm across "hosts": network namespaces this test makes itself (`ip netns`, veth), the
//! world-sim on one, robot-nodes on two, a zenoh router (`mrta router`) on each robot host that
//! its robots connect to, talking over the namespaces' own addresses only. A run
//! equals the local engine; then the link to one host is cut mid-run (`ip link set down`): the
//! robots beyond it are declared failed after the lease, the run goes on, and its result replays
//! on the local engine. Needs root and iproute2 (.ci/run installs it); without them the test
//! says SKIPPED. Every namespace is deleted, also on failure.

mod support;

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;

use mrta_common::decision::BuiltinPolicy;
use mrta_common::preset::Preset;
use mrta_common::scenario::FailureSpec;
use mrta_launch::swarm::free_port;
use support::*;

/// Namespaces made by this test, deleted on drop (their veths go with them).
struct Hosts(Vec<String>);

impl Drop for Hosts {
    fn drop(&mut self) {
        for ns in &self.0 {
            let _ = Command::new("ip").args(["netns", "del", ns]).status();
        }
    }
}

fn ip(args: &[&str]) -> bool {
    Command::new("ip")
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

fn must(args: &[&str]) {
    assert!(ip(args), "ip {}", args.join(" "));
}

/// Three hosts: `w` (the world-sim), `a` and `b` (robots), each linked to `w` by a veth pair
/// on its own /30; loopback up everywhere. `None` when this machine cannot make namespaces.
fn hosts(tag: &str) -> Option<(Hosts, [String; 3], [String; 2])> {
    let id = std::process::id() % 200 + 20;
    let names = ["w", "a", "b"].map(|h| format!("mrta-{tag}-{h}-{}", std::process::id()));
    if !ip(&["netns", "add", &names[0]]) {
        return None;
    }
    let mut made = Hosts(vec![names[0].clone()]);
    for n in &names[1..] {
        must(&["netns", "add", n]);
        made.0.push(n.clone());
    }
    for n in &names {
        must(&["-n", n, "link", "set", "lo", "up"]);
    }
    let mut world_addrs = [String::new(), String::new()];
    for (i, host) in names[1..].iter().enumerate() {
        let (vw, vh) = (format!("vw{i}{id}"), format!("vh{i}{id}"));
        must(&[
            "link", "add", &vw, "netns", &names[0], "type", "veth", "peer", "name", &vh, "netns",
            host,
        ]);
        let net = format!("10.{id}.{i}");
        must(&[
            "-n",
            &names[0],
            "addr",
            "add",
            &format!("{net}.1/30"),
            "dev",
            &vw,
        ]);
        must(&[
            "-n",
            host,
            "addr",
            "add",
            &format!("{net}.2/30"),
            "dev",
            &vh,
        ]);
        must(&["-n", &names[0], "link", "set", &vw, "up"]);
        must(&["-n", host, "link", "set", &vh, "up"]);
        world_addrs[i] = format!("{net}.1");
    }
    Some((made, names, world_addrs))
}

/// `mrta ARGS..` inside namespace `ns`, output piped.
fn in_ns(ns: &str, args: &[String]) -> Child {
    Command::new("ip")
        .args(["netns", "exec", ns, MRTA])
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("ip netns exec starts")
}

/// The same with its output dropped (a router runs until killed: nobody reads its pipes).
fn in_ns_quiet(ns: &str, args: &[String]) -> Child {
    Command::new("ip")
        .args(["netns", "exec", ns, MRTA])
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("ip netns exec starts")
}

fn strings(a: &[&str]) -> Vec<String> {
    a.iter().map(|s| s.to_string()).collect()
}

/// One run: the world-sim in `w` listening on both links; on `a` and `b` a router listening on
/// the host's loopback and connected to the world's address on its link; robots 0-2 on `a`,
/// 3-5 on `b`, each connecting to its own host's router. With `cut`, the world holds event 15
/// and the link to `b` goes down; `lease` seconds later its robots are gone.
fn run(d: &Path, names: &[String; 3], world: &[String; 2], cut: bool) -> Output {
    let scenario = d.join("s.json");
    let key = d.join("key");
    let run_id = unique_run_id(if cut { "netns-cut" } else { "netns" });
    let port = free_port().expect("port");
    let result = d.join(if cut { "cut.json" } else { "swarm.json" });
    let common = strings(&[
        "--scenario",
        scenario.to_str().expect("utf-8"),
        "--seed",
        "3",
        "--run-id",
        &run_id,
        "--key-file",
        key.to_str().expect("utf-8"),
        "--timeout",
        "20",
        "--lease",
        "1",
    ]);
    let mut w = strings(&[
        "world-sim",
        "--out",
        result.to_str().expect("utf-8"),
        "--startup-timeout",
        "30",
    ]);
    for a in world {
        w.extend(strings(&["--listen", &format!("tcp/{a}:{port}")]));
    }
    if cut {
        w.extend(strings(&["--drill-hold", "15", "--status"]));
    }
    w.extend(common.clone());
    let mut world_sim = in_ns(&names[0], &w);
    let local = format!("tcp/127.0.0.1:{}", free_port().expect("port"));
    let _routers = Reap(
        [(&names[1], &world[0]), (&names[2], &world[1])]
            .into_iter()
            .map(|(host, addr)| {
                in_ns_quiet(
                    host,
                    &strings(&[
                        "router",
                        "--listen",
                        &local,
                        "--connect",
                        &format!("tcp/{addr}:{port}"),
                        "--lease",
                        "1",
                    ]),
                )
            })
            .collect(),
    );
    let mut robots = Vec::new();
    for k in 0..6u32 {
        let host = if k < 3 { &names[1] } else { &names[2] };
        let mut r = strings(&["robot-node", "--robot", &k.to_string(), "--connect", &local]);
        r.extend(common.clone());
        robots.push(in_ns(host, &r));
    }
    if cut {
        // Wait for the hold, then cut host b's link.
        use std::io::BufRead;
        let stdout = world_sim.stdout.take().expect("status");
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stdout)
                .lines()
                .map_while(Result::ok)
            {
                if line.starts_with("held ") {
                    let _ = tx.send(());
                }
            }
        });
        rx.recv_timeout(Duration::from_secs(60))
            .expect("the world holds event 15");
        must(&[
            "-n",
            &names[2],
            "link",
            "set",
            &format!("vh1{}", std::process::id() % 200 + 20),
            "down",
        ]);
    }
    let out = wait_bounded(world_sim, Duration::from_secs(120), "world-sim");
    for (k, r) in robots.into_iter().enumerate() {
        let _ = wait_bounded(r, Duration::from_secs(60), &format!("robot-node {k}"));
    }
    assert_eq!(processes_with(&run_id), Vec::<u32>::new(), "processes left");
    out
}

#[test]
fn a_swarm_across_three_hosts_and_a_link_cut_mid_run() {
    let Some((_hosts, names, world)) = hosts("t") else {
        println!("SKIPPED: cannot make network namespaces here (needs root and iproute2)");
        return;
    };
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let scenario = Preset::Bigcam.generate(60, 6, 3);
    std::fs::write(d.join("s.json"), scenario.to_json()).expect("scenario");
    ok(
        &wait_bounded(
            mrta(["key", "--out", d.join("key").to_str().expect("utf-8")]),
            Duration::from_secs(10),
            "key",
        ),
        "mrta key",
    );
    let (local, _) = mrta_launch::run::run_local(&scenario, BuiltinPolicy::Expert, 3);

    let out = run(d, &names, &world, false);
    ok(&out, "world-sim across hosts");
    let swarm = read_result(&d.join("swarm.json"));
    assert_same_log(&swarm.decisions, &local.decisions, "across hosts");

    let out = run(d, &names, &world, true);
    ok(&out, "world-sim with host b cut off");
    let cut = read_result(&d.join("cut.json"));
    let mut failed: Vec<u32> = cut
        .failures
        .iter()
        .filter(|f| f.time.is_some())
        .map(|f| f.robot)
        .collect();
    failed.sort_unstable();
    assert_eq!(
        failed,
        [3, 4, 5],
        "the robots beyond the cut: {:?}",
        cut.failures
    );
    let mut replay = scenario.clone();
    replay.failures = cut
        .failures
        .iter()
        .map(|f| FailureSpec {
            robot: f.robot,
            time: None,
            event: Some(f.event),
        })
        .collect();
    let (again, _) = mrta_launch::run::run_local(&replay, BuiltinPolicy::Expert, 3);
    assert_same_log(
        &cut.decisions,
        &again.decisions,
        "with a cut link, replayed",
    );
}
