//! `mrta bench wire`: the cost of sealing and opening a message (HMAC-SHA256 tag) next to
//! encoding and parsing it alone, on the swarm's typical messages.

use mrta_common::env::Target;
use mrta_common::geom::Point;
use mrta_common::knowledge::{RobotRecord, Stamp, TaskRecord};
use mrta_common::measure::{median, timed};
use mrta_common::world::{Action, Event};
use mrta_swarm::delta::Delta;
use mrta_swarm::wire::{self, Auth, Msg, RunKey};

/// One message kind's medians, nanoseconds.
#[derive(Debug, Clone)]
pub struct WireRow {
    pub what: &'static str,
    pub bytes: usize,
    /// `encode` (with the tag) then `decode` (checking it).
    pub sealed_ns: f64,
    /// The same bytes through `peek` and postcard alone, no tag work.
    pub plain_ns: f64,
}

fn reply(records: u32) -> Msg {
    let robot = RobotRecord {
        target: Some(Target::Task(3)),
        departure: 1.5,
        arrival: 9.25,
        dest: Point::new(0.25, 0.75),
        range_after: 2.0,
        payload: 4,
        retired: false,
        stamp: Stamp::new(1.5, 7),
    };
    let task = TaskRecord {
        remaining: 3,
        observed_at: 2.0,
        stamp: Stamp::new(2.0, 8),
    };
    Msg::Reply {
        index: 1000,
        from: 3,
        delta: Delta {
            robots: (0..records / 2).map(|k| (k, robot)).collect(),
            tasks: (0..records / 2).map(|i| (i, task)).collect(),
        },
    }
}

/// Medians over `reps` repetitions of 1000 round trips each.
pub fn run(reps: usize) -> Vec<WireRow> {
    let auth = Auth::new(RunKey([3; 32]), "bench");
    let samples = [
        (
            "Choice",
            Msg::Choice {
                index: 1000,
                robot: 7,
                action: Action::Task(12),
                seconds: 1e-4,
                fallback: false,
            },
        ),
        (
            "Event",
            Msg::Event {
                event: Event {
                    index: 1000,
                    time: 12.5,
                    robot: 7,
                    task_arrival: None,
                    wait_until: None,
                    released: 0,
                    release_pending: false,
                    failed: 0,
                },
                from: vec![1, 2],
                keep: 990,
                rescued: Default::default(),
            },
        ),
        ("Reply, 20 records", reply(20)),
        ("Reply, 200 records", reply(200)),
    ];
    let mut rows = Vec::new();
    for (what, msg) in samples {
        let bytes = wire::encode(&auth, &msg);
        let (mut sealed, mut plain) = (Vec::new(), Vec::new());
        for _ in 0..reps.max(1) {
            let ((), s) = timed(|| {
                for _ in 0..1000 {
                    let b = wire::encode(&auth, std::hint::black_box(&msg));
                    let _ = std::hint::black_box(wire::decode(&auth, &b));
                }
            });
            sealed.push(s * 1e6);
            let ((), p) = timed(|| {
                for _ in 0..1000 {
                    let b = postcard::to_allocvec(std::hint::black_box(&msg)).unwrap_or_default();
                    let _ = std::hint::black_box(&b);
                    let _ = std::hint::black_box(wire::peek(&bytes));
                }
            });
            plain.push(p * 1e6);
        }
        rows.push(WireRow {
            what,
            bytes: bytes.len(),
            sealed_ns: median(&mut sealed),
            plain_ns: median(&mut plain),
        });
    }
    rows
}

pub fn table(rows: &[WireRow]) -> String {
    let mut s = String::from(
        "| message | bytes | encode + decode, sealed (ns) | encode + parse, no tag (ns) | tag cost (ns) |\n\
         |---|---|---|---|---|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {:.0} | {:.0} | {:.0} |\n",
            r.what,
            r.bytes,
            r.sealed_ns,
            r.plain_ns,
            r.sealed_ns - r.plain_ns
        ));
    }
    s
}
