//! A swarm across hosts over zenoh's TLS links with mutual authentication, as docs/swarm.md
//! tells users to run it: a run key file (`mrta key`), a certificate authority, a certificate
//! for the world-sim's router and one for the robots, the standalone world-sim and robot-node
//! processes started by hand with `--key-file`, `--listen tls/..` / `--connect tls/..` and a
//! zenoh config file each. The run's log equals the local engine's; a session whose
//! certificate the authority did not sign cannot join the router at all.

mod support;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use mrta_launch::swarm::free_port;
use rcgen::{BasicConstraints, CertificateParams, IsCa, Issuer, KeyPair};
use support::*;

/// A certificate and its key, as PEM files.
struct Pem {
    cert: PathBuf,
    key: PathBuf,
}

fn write_pem(dir: &Path, name: &str, cert: &rcgen::Certificate, key: &KeyPair) -> Pem {
    let pem = Pem {
        cert: dir.join(format!("{name}.pem")),
        key: dir.join(format!("{name}.key")),
    };
    std::fs::write(&pem.cert, cert.pem()).expect("write certificate");
    std::fs::write(&pem.key, key.serialize_pem()).expect("write key");
    pem
}

/// A certificate for this host (localhost, 127.0.0.1) signed by `issuer`.
fn leaf(dir: &Path, name: &str, issuer: &Issuer<'_, KeyPair>) -> Pem {
    let key = KeyPair::generate().expect("key");
    let params = CertificateParams::new(vec!["localhost".to_string(), "127.0.0.1".to_string()])
        .expect("params");
    let cert = params.signed_by(&key, issuer).expect("sign");
    write_pem(dir, name, &cert, &key)
}

/// A certificate authority: its certificate file and the issuer that signs with it.
fn authority(dir: &Path, name: &str) -> (PathBuf, Issuer<'static, KeyPair>) {
    let key = KeyPair::generate().expect("key");
    let mut params = CertificateParams::new(Vec::<String>::new()).expect("params");
    params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    let cert = params.self_signed(&key).expect("self-sign");
    let pem = write_pem(dir, name, &cert, &key);
    (pem.cert, Issuer::new(params, key))
}

/// A zenoh config file: no scouting, TLS with mutual authentication against `ca`, `own` as
/// this side's certificate (for listening and for connecting).
fn tls_config(path: &Path, ca: &Path, own: &Pem) {
    let text = format!(
        r#"{{
  scouting: {{ multicast: {{ enabled: false }}, delay: 0 }},
  connect: {{ timeout_ms: 10000 }},
  transport: {{ link: {{ tls: {{
    root_ca_certificate: "{ca}",
    listen_certificate: "{cert}",
    listen_private_key: "{key}",
    connect_certificate: "{cert}",
    connect_private_key: "{key}",
    enable_mtls: true,
    verify_name_on_connect: true,
  }} }} }},
}}
"#,
        ca = ca.display(),
        cert = own.cert.display(),
        key = own.key.display(),
    );
    std::fs::write(path, text).expect("write zenoh config");
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

#[test]
fn a_run_over_mutual_tls_with_a_key_file_equals_the_local_engine() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let (ca, issuer) = authority(d, "ca");
    let world_pem = leaf(d, "world", &issuer);
    let robot_pem = leaf(d, "robot", &issuer);
    let (world_cfg, robot_cfg) = (d.join("world.json5"), d.join("robot.json5"));
    tls_config(&world_cfg, &ca, &world_pem);
    tls_config(&robot_cfg, &ca, &robot_pem);

    let scenario = d.join("s.json");
    let key = d.join("run.key");
    let gen = Command::new(MRTA)
        .args([
            "generate", "--preset", "capamtd", "--tasks", "30", "--robots", "4",
        ])
        .args(["--seed", "5", "--out", &s(&scenario)])
        .output()
        .expect("mrta generate");
    ok(&gen, "mrta generate");
    let made = Command::new(MRTA)
        .args(["key", "--out", &s(&key)])
        .output()
        .expect("mrta key");
    ok(&made, "mrta key");

    let run_id = unique_run_id("tls");
    let endpoint = format!("tls/127.0.0.1:{}", free_port().expect("port"));
    let result = d.join("swarm.json");
    let common = |cfg: &Path| -> Vec<String> {
        [
            "--scenario",
            &s(&scenario),
            "--seed",
            "5",
            "--run-id",
            &run_id,
            "--key-file",
            &s(&key),
            "--timeout",
            "20",
            // The test is about TLS, not failure detection: a lease longer than the default
            // 2 s keeps a session of a robot starved on a loaded machine (TLS handshakes of
            // five processes and the other test's sessions at once) from expiring before the
            // run starts, which the world takes for the robot leaving.
            "--lease",
            "10",
            "--zenoh-config",
            &s(cfg),
        ]
        .map(String::from)
        .to_vec()
    };
    let mut world_args = vec!["world-sim".to_string(), "--listen".into(), endpoint.clone()];
    world_args.extend(common(&world_cfg));
    world_args.extend([
        "--out".into(),
        s(&result),
        "--startup-timeout".into(),
        "60".into(),
    ]);
    let world = mrta(&world_args);
    let mut robots = Reap(Vec::new());
    let mut robot_logs = Vec::new();
    for k in 0..4 {
        let mut args = vec![
            "robot-node".to_string(),
            "--robot".into(),
            k.to_string(),
            "--connect".into(),
            endpoint.clone(),
        ];
        args.extend(common(&robot_cfg));
        let log = d.join(format!("robot-{k}.log"));
        robots.0.push(mrta_logged(&args, &log));
        robot_logs.push(log);
    }
    let out = wait_bounded(world, RUN_LIMIT, "world-sim over TLS");
    assert!(
        out.status.success(),
        "world-sim over TLS failed: {}\n{}\nthe robots' standard error:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
        logs(&robot_logs)
    );
    // Every robot leaves by itself once the world says Stop.
    let until = Instant::now() + Duration::from_secs(30);
    for (k, c) in robots.0.iter_mut().enumerate() {
        let status = loop {
            if let Some(st) = c.try_wait().expect("robot status") {
                break st;
            }
            assert!(
                Instant::now() < until,
                "robot-node {k} did not exit after Stop"
            );
            std::thread::sleep(Duration::from_millis(50));
        };
        assert!(
            status.success(),
            "robot-node {k}: {status}\n{}",
            logs(&robot_logs[k..=k])
        );
    }
    let local = run_to_file(
        d,
        "local",
        "tls",
        &["--scenario", &s(&scenario), "--seed", "5"],
    );
    let (a, b) = (read_result(&result), read_result(&local));
    assert!(
        a.decisions.len() > 20,
        "a real episode: {}",
        a.decisions.len()
    );
    assert_same_log(&a.decisions, &b.decisions, "over TLS");
}

#[test]
fn a_session_without_a_certificate_of_the_authority_cannot_join() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let (ca, issuer) = authority(d, "ca");
    let router_pem = leaf(d, "router", &issuer);
    // Another authority signs the intruder's certificate.
    let (_, other) = authority(d, "other");
    let intruder_pem = leaf(d, "intruder", &other);
    let port = free_port().expect("port");
    let endpoint = format!("tls/127.0.0.1:{port}");
    let (router_cfg, intruder_cfg) = (d.join("router.json5"), d.join("intruder.json5"));
    tls_config(&router_cfg, &ca, &router_pem);
    // The intruder trusts the router's authority: only its own certificate is foreign.
    tls_config(&intruder_cfg, &ca, &intruder_pem);
    let config = |path: &Path, mode: &str, key: &str, ep: &str| {
        let mut c = zenoh::Config::from_file(path).expect("config");
        c.insert_json5("mode", &format!("\"{mode}\""))
            .expect("mode");
        c.insert_json5(key, &format!("[\"{ep}\"]"))
            .expect("endpoint");
        c
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .expect("runtime");
    rt.block_on(async {
        let router = zenoh::open(config(&router_cfg, "router", "listen/endpoints", &endpoint))
            .await
            .expect("the router opens");
        let mut intruder = config(&intruder_cfg, "client", "connect/endpoints", &endpoint);
        intruder
            .insert_json5("connect/timeout_ms", "2000")
            .expect("timeout");
        let joined = tokio::time::timeout(Duration::from_secs(30), zenoh::open(intruder))
            .await
            .expect("zenoh::open gives up within its connect timeout");
        assert!(
            joined.is_err(),
            "a client with a certificate of another authority joined the router"
        );
        // A client with the authority's certificate does join: the refusal above is the
        // certificate's, not a broken setup.
        let good_pem = leaf(d, "good", &issuer);
        let good_cfg = d.join("good.json5");
        tls_config(&good_cfg, &ca, &good_pem);
        let good = config(&good_cfg, "client", "connect/endpoints", &endpoint);
        let session = tokio::time::timeout(Duration::from_secs(30), zenoh::open(good))
            .await
            .expect("bounded")
            .expect("a client with the authority's certificate joins");
        let _ = session.close().await;
        let _ = router.close().await;
    });
}
