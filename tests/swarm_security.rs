//! A session on the run's router that is not part of the run cannot change it: every message
//! is sealed with the run's key, which the launcher hands its children on their standard input.
//! The attacker here sees every message of the run, answers each Event first with a forged
//! Choice (retire) and forged empty Replies from every holder it names, sends Stop and a Bye
//! with 999 fallbacks, declares and drops liveliness tokens of robots and of the world, and
//! replays every real message it sees. The run ends well, its result equals the local engine's
//! byte for byte (but for the engine's name), and the refusals are counted.

mod support;

use std::time::{Duration, Instant};

use mrta_common::decision::BuiltinPolicy;
use mrta_common::preset::Preset;
use mrta_common::world::Action;
use mrta_launch::swarm::{free_port, run_swarm};
use mrta_swarm::delta::Delta;
use mrta_swarm::wire::{self, Auth, Msg, NodeStats, RunKey};
use support::*;
use zenoh::sample::Locality;

/// What the attacker did, for the test's own checks.
#[derive(Debug, Default)]
struct Attack {
    events_seen: u64,
    forged: u64,
    replayed: u64,
    tokens: u64,
}

/// The attacker's own zenoh router on 127.0.0.1:`port`, which the run's world-sim joins
/// (`--connect`): the attacker is on the run's network before any robot starts, so it sees the
/// whole run, and what it puts reaches every process of it.
fn attacker_router(port: u16) -> zenoh::Config {
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", "\"router\"").expect("mode");
    config
        .insert_json5("scouting/multicast/enabled", "false")
        .expect("scouting");
    config.insert_json5("scouting/delay", "0").expect("delay");
    config
        .insert_json5("listen/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .expect("endpoint");
    config
}

#[test]
fn a_foreign_session_that_forges_and_replays_changes_nothing() {
    // Limited range and many robots: a run of thousands of events that lasts seconds.
    let scenario = Preset::Capamtd.generate(250, 30, 9);
    let run_id = unique_run_id("forge");
    let (port, theirs) = (free_port().expect("port"), free_port().expect("port"));
    let mut opts = options(&run_id, port);
    opts.zenoh.connect = vec![format!("tcp/127.0.0.1:{theirs}")];
    // The attacker has the run id (it is on every child's command line) but not the key.
    let forger = Auth::new(RunKey([0xa5; 32]), &run_id);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .expect("runtime");
    let (session, sub) = rt.block_on(async {
        let session = zenoh::open(attacker_router(theirs))
            .await
            .expect("attacker session");
        let sub = session
            .declare_subscriber(format!("mrta/{run_id}/**"))
            .await
            .expect("subscribe to the run");
        (session, sub)
    });
    let swarm = {
        let scenario = scenario.clone();
        std::thread::spawn(move || run_swarm(&scenario, "expert", 9, &opts))
    };
    let attack = rt.block_on(async {
        let world = format!("mrta/{run_id}/world");
        let robot = |k: u32| format!("mrta/{run_id}/robot/{k}");
        let mut attack = Attack::default();
        let mut once = false;
        let mut tokens = Vec::new();
        let deadline = Instant::now() + Duration::from_secs(150);
        while !swarm.is_finished() && Instant::now() < deadline {
            let Ok(Ok(sample)) =
                tokio::time::timeout(Duration::from_millis(50), sub.recv_async()).await
            else {
                continue;
            };
            let key = sample.key_expr().as_str().to_string();
            let bytes = sample.payload().to_bytes().to_vec();
            let Ok(msg) = wire::peek(&bytes) else {
                continue;
            };
            let mut forge = Vec::new();
            if let Msg::Event { event, from, .. } = &msg {
                attack.events_seen += 1;
                forge.push((
                    world.clone(),
                    Msg::Choice {
                        index: event.index,
                        robot: event.robot,
                        action: Action::Retire,
                        seconds: 0.0,
                        fallback: false,
                    },
                ));
                for &h in from {
                    forge.push((
                        robot(event.robot),
                        Msg::Reply {
                            index: event.index,
                            from: h,
                            delta: Delta::default(),
                        },
                    ));
                }
                if !once {
                    once = true;
                    forge.push((format!("mrta/{run_id}/robot/*"), Msg::Stop { error: None }));
                    forge.push((
                        world.clone(),
                        Msg::Bye {
                            robot: 0,
                            policy: "expert".to_string(),
                            fallbacks: 999,
                            stats: NodeStats::default(),
                        },
                    ));
                    forge.push((
                        world.clone(),
                        Msg::Hello {
                            robot: 1,
                            policy: "expert".into(),
                            scenario: String::new(),
                            seed: 0,
                        },
                    ));
                    // Tokens of a robot and of the world: one kept, one dropped at once.
                    for name in ["robot/1", "world", "robot/2"] {
                        let token = session
                            .liveliness()
                            .declare_token(format!("mrta/{run_id}/alive/{name}"))
                            .await
                            .expect("token");
                        attack.tokens += 1;
                        tokens.push(token);
                    }
                    if let Some(t) = tokens.pop() {
                        t.undeclare().await.expect("drop a token");
                    }
                }
            }
            for (to, m) in forge {
                session
                    .put(to, wire::encode(&forger, &m))
                    .allowed_destination(Locality::Remote)
                    .await
                    .expect("put a forgery");
                attack.forged += 1;
            }
            // Every real message, once more, to where it went (the attacker's own puts do not
            // come back to it: remote destinations only).
            session
                .put(key, bytes)
                .allowed_destination(Locality::Remote)
                .await
                .expect("replay");
            attack.replayed += 1;
        }
        drop(tokens);
        let _ = session.close().await;
        attack
    });
    let run = swarm
        .join()
        .expect("swarm thread")
        .expect("the run ends well despite the attacker");
    eprintln!(
        "{attack:?}; refused: {} by the world, {} in all",
        run.stats.world_refused,
        run.stats.refused()
    );
    assert!(
        attack.events_seen > 100,
        "the attacker saw the run: {attack:?}"
    );
    assert!(attack.forged > attack.events_seen && attack.replayed > attack.events_seen);
    let (local, _) =
        mrta_launch::run::run_local(&scenario, BuiltinPolicy::parse("expert").expect("p"), 9);
    assert_same_log(&run.result.decisions, &local.decisions, "under attack");
    assert_eq!(
        run.result
            .to_json()
            .replace("\"engine\": \"swarm\"", "\"engine\": \"local\""),
        local.to_json(),
        "the result files differ beyond the engine's name"
    );
    assert_eq!(run.result.fallbacks, 0, "the forged Bye's 999 fallbacks");
    // Forgeries fail their tag; replays fail the protocol (an old index, a second reply).
    assert!(
        run.stats.world_refused >= attack.events_seen,
        "every forged Choice refused and counted: {} < {}",
        run.stats.world_refused,
        attack.events_seen
    );
    assert!(
        run.stats.refused() >= attack.forged,
        "every forgery refused and counted: {} < {}",
        run.stats.refused(),
        attack.forged
    );
    assert_eq!(
        processes_with(&run_id),
        Vec::<u32>::new(),
        "processes left behind"
    );
}
