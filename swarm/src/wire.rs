//! The swarm's messages on the wire: one enum, one [`encode`] / [`decode`] pair.
//!
//! A message is the wire version as two little-endian bytes, a 32-byte tag, then the [`Msg`]
//! in postcard 1.x (serde; its format is documented and stable since 1.0). The tag is an
//! HMAC-SHA256 with the run's key ([`RunKey`]) over a domain string, the run id, the sender the
//! message claims ([`Msg::sender`]) and the body: a session without the key cannot make a
//! message any process of the run accepts, nor move a real one to another run or sender.
//! Decoding refuses a foreign version, a wrong tag, a body that does not parse, and trailing
//! bytes, with an error that says which; it never panics, whatever the bytes. The golden-bytes
//! test below pins the format: changing it means bumping [`WIRE_VERSION`].

use hmac::{Hmac, Mac};
use serde::{Deserialize, Serialize};
use sha2::Sha256;

use crate::delta::Delta;
use mrta_common::env::Target;
use mrta_common::geom::Point;
use mrta_common::knowledge::{RobotRecord, Stamp, TaskRecord};
use mrta_common::world::{Action, Event};

/// The version this build speaks; first in every message.
pub const WIRE_VERSION: u16 = 9;

/// Bytes of the tag after the version.
pub const TAG_LEN: usize = 32;

/// Bytes before the body: version and tag.
pub const HEADER_LEN: usize = 2 + TAG_LEN;

/// A run's secret: 32 random bytes the launcher draws and gives every process of the run
/// (never on a command line or in the environment). Its `Debug` does not show it.
#[derive(Clone, PartialEq, Eq)]
pub struct RunKey(pub [u8; 32]);

impl std::fmt::Debug for RunKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("RunKey(..)")
    }
}

/// Why text is not a run key.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("a run key is 64 hexadecimal digits (32 bytes), got {0} characters that are not")]
pub struct BadKey(pub usize);

impl RunKey {
    /// A new key from the operating system's random source.
    pub fn generate() -> Result<Self, getrandom::Error> {
        let mut key = [0u8; 32];
        getrandom::fill(&mut key)?;
        Ok(RunKey(key))
    }

    /// The key as 64 lower-case hexadecimal digits (what key files and the launcher's pipe
    /// hold).
    pub fn to_hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// A key from 64 hexadecimal digits, surrounding white space ignored.
    pub fn from_hex(text: &str) -> Result<Self, BadKey> {
        let t = text.trim();
        let bad = || BadKey(t.chars().count());
        if t.len() != 64 || !t.is_ascii() {
            return Err(bad());
        }
        let mut key = [0u8; 32];
        for (i, b) in key.iter_mut().enumerate() {
            *b = u8::from_str_radix(&t[2 * i..2 * i + 2], 16).map_err(|_| bad())?;
        }
        Ok(RunKey(key))
    }
}

/// Who sends a message: the world, or robot k. Part of what the tag covers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sender {
    World,
    Robot(u32),
}

/// What a process needs to seal and open the messages of one run: its key and its id.
#[derive(Clone, Debug)]
pub struct Auth {
    key: RunKey,
    run_id: String,
}

impl Auth {
    pub fn new(key: RunKey, run_id: &str) -> Self {
        Auth {
            key,
            run_id: run_id.to_string(),
        }
    }

    fn tag(&self, sender: Sender, body: &[u8]) -> Hmac<Sha256> {
        // 32-byte keys are always accepted (HMAC takes keys of any length).
        let mut mac = match Hmac::<Sha256>::new_from_slice(&self.key.0) {
            Ok(m) => m,
            Err(e) => unreachable!("HMAC takes any key length: {e}"),
        };
        mac.update(b"mrta-swarm wire 9\0");
        mac.update(&(self.run_id.len() as u64).to_le_bytes());
        mac.update(self.run_id.as_bytes());
        let who = match sender {
            Sender::World => u64::MAX,
            Sender::Robot(k) => u64::from(k),
        };
        mac.update(&who.to_le_bytes());
        mac.update(body);
        mac
    }
}

/// Measurements a robot-node reports when the run ends. Wall-clock figures, kept out of the
/// decision log.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NodeStats {
    /// Messages this robot sent (replies, pushes, choices).
    pub messages: u64,
    /// Their encoded size in bytes.
    pub bytes: u64,
    /// Decisions this robot made. (What each took travels with its `Choice`: a robot that
    /// never says goodbye still has its decisions measured, and a `Bye` stays small.)
    pub decisions: u64,
    /// Peak resident set size (VmHWM) of the process in KiB, 0 when unknown.
    pub max_rss_kib: u64,
    /// Messages on its key this robot refused: bad tag, garbage, or not fitting the protocol.
    pub refused: u64,
    /// The largest message it sent, in bytes.
    pub largest: u64,
}

/// Every message of the swarm protocol. `index` is always the decision event's index.
///
/// Knowledge moves by deferred delivery (docs/swarm.md): after event x, every robot that took
/// part in it knows K_x, the decider's knowledge after its decision, but only the decider holds
/// it; whoever needs it next is sent what it lacks of it, by the decider.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Msg {
    /// World to robot `event.robot`: your decision event. `from`: the robots (ascending) that
    /// hold knowledge of robots in your comm range (yours included) that you lack; each is
    /// called and sends you a `Reply`: merge them all before you decide. `keep`: you will not
    /// be asked for a snapshot of an event before it, so you may forget what only those needed.
    /// `rescued`: the records that holders which failed (SPEC 7.3) would have sent, served by
    /// the world from its own truth (docs/swarm.md, "Robot failures"); merge them too.
    Event {
        event: Event,
        from: Vec<u32>,
        keep: u64,
        rescued: Delta,
    },
    /// World to a holder: robot `robot` decides at event `index`; send it the records of your
    /// knowledge as it was right after your decision of event `snapshot` that are stamped in
    /// `events` (inclusive ranges, ascending, disjoint): the events it does not know of.
    Call {
        index: u64,
        robot: u32,
        snapshot: u64,
        events: Vec<(u64, u64)>,
    },
    /// A called holder to the deciding robot: the records it lacks.
    Reply { index: u64, from: u32, delta: Delta },
    /// The deciding robot to the world. `seconds`: the wall time the decision took (a
    /// measurement, never part of the decision log); `fallback`: whether the policy's output
    /// was unusable and the expert rule decided (counted by the world, so a robot that fails
    /// later takes nothing of the result with it).
    Choice {
        index: u64,
        robot: u32,
        action: Action,
        seconds: f64,
        fallback: bool,
    },
    /// World to every robot: the run is over; `error` says why when it failed.
    Stop { error: Option<String> },
    /// A robot to the world after `Stop`, right before it leaves: the name of the policy it ran
    /// and how many of its decisions fell back to the expert rule (both go into the result
    /// file, so the world needs no policy of its own), and its measurements.
    Bye {
        robot: u32,
        policy: String,
        fallbacks: u64,
        stats: NodeStats,
    },
    /// A robot to the world once it is subscribed: it is ready. (Its liveliness token says
    /// when it leaves; a token carries no tag, so readiness is this message's.)
    /// `policy`: the name of the policy it runs (the result file names it, also for a robot
    /// that fails before its `Bye`). `scenario`: the SHA-256 of its scenario's canonical JSON
    /// (the run's, or its robots' copy), and `seed`: the run seed it was given; the world
    /// refuses to start a run whose robots disagree with it, naming the robot and what differs.
    Hello {
        robot: u32,
        policy: String,
        scenario: String,
        seed: u64,
    },
    /// World to every robot: task `task` is released at `time` (SPEC 7.2), at (x, y), with
    /// its demand and deadline; until now it existed for no robot (a robot-node runs on the
    /// robots' copy of the scenario, which withholds it). Every `Event` counts the releases
    /// before it, so a robot whose event comes first waits for this.
    Release {
        task: u32,
        time: f64,
        x: f64,
        y: f64,
        demand: u32,
        deadline: f64,
    },
    /// World to every robot: robot `robot` failed at `time`, stopped at (x, y) (SPEC 7.3). Every
    /// other robot replaces its record of it by the failure record; the robot itself, if it
    /// is still running (a failure the scenario schedules), crashes at once, without a `Bye`.
    /// Every `Event` counts the failures before it.
    Fail {
        robot: u32,
        time: f64,
        x: f64,
        y: f64,
    },
    /// World to the deciding robot: holder `from`, called for event `index`, was lost before
    /// its reply could be counted on; `delta` is what it would have sent (SPEC 7.3: the world
    /// answers for a failed holder). Taken as `from`'s reply, unless that came already.
    Rescue { index: u64, from: u32, delta: Delta },
}

impl Msg {
    /// The variant's name, for logs and errors.
    pub fn kind(&self) -> &'static str {
        match self {
            Msg::Event { .. } => "Event",
            Msg::Call { .. } => "Call",
            Msg::Reply { .. } => "Reply",
            Msg::Choice { .. } => "Choice",
            Msg::Stop { .. } => "Stop",
            Msg::Bye { .. } => "Bye",
            Msg::Hello { .. } => "Hello",
            Msg::Release { .. } => "Release",
            Msg::Fail { .. } => "Fail",
            Msg::Rescue { .. } => "Rescue",
        }
    }

    /// Who the message says sent it: the world for Event, Call, Stop, Release and Fail; the robot it
    /// names for the others.
    pub fn sender(&self) -> Sender {
        match self {
            Msg::Event { .. }
            | Msg::Call { .. }
            | Msg::Stop { .. }
            | Msg::Release { .. }
            | Msg::Fail { .. }
            | Msg::Rescue { .. } => Sender::World,
            Msg::Reply { from, .. } => Sender::Robot(*from),
            Msg::Choice { robot, .. } | Msg::Bye { robot, .. } | Msg::Hello { robot, .. } => {
                Sender::Robot(*robot)
            }
        }
    }
}

/// Why bytes are not a message of this build.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    #[error("message of {0} bytes is too short to hold the wire version and the tag")]
    Short(usize),
    #[error("message tag does not match: not sealed with this run's key, for this run, by the sender it names")]
    Tag,
    #[error("message has wire version {found}, this build speaks version {WIRE_VERSION}")]
    Version { found: u16 },
    #[error("message body does not parse as wire version {WIRE_VERSION}: {0}")]
    Body(String),
    #[error("message has {0} trailing bytes after its end")]
    Trailing(usize),
}

/// The bytes of a message, sealed for `auth`'s run.
pub fn encode(auth: &Auth, msg: &Msg) -> Vec<u8> {
    let mut out = Vec::with_capacity(64);
    out.extend_from_slice(&WIRE_VERSION.to_le_bytes());
    out.extend_from_slice(&[0; TAG_LEN]);
    // Serializing into a Vec fails only for types serde cannot express (maps of unknown
    // length, ...); `Msg` has none, so the error branch is unreachable in practice.
    let mut out = match postcard::to_extend(msg, out) {
        Ok(v) => v,
        Err(e) => unreachable!("postcard cannot encode a Msg: {e}"),
    };
    let tag = auth
        .tag(msg.sender(), &out[HEADER_LEN..])
        .finalize()
        .into_bytes();
    out[2..HEADER_LEN].copy_from_slice(&tag);
    out
}

/// The smallest message limit a run gets: far above any message of a small run, below what
/// lets a peer make a process buffer gigabytes (zenoh's own default is 1 GiB).
pub const MIN_MESSAGE_LIMIT: usize = 1 << 20;

/// The largest message of a run is a `Reply` that holds a record of every robot and every task
/// (a delta holds each id once); the limit is twice that (a `Call`'s event ranges and a
/// `Stop`'s text have room), and at least [`MIN_MESSAGE_LIMIT`]. Every process sends nothing
/// larger and has zenoh drop anything larger it receives
/// (`transport/link/rx/max_message_size`, [`crate::net::ZenohArgs::config`]).
pub fn message_limit(tasks: usize, robots: usize) -> usize {
    let reply = HEADER_LEN
        + 1 // variant
        + VARINT_U64 // index
        + VARINT_U32 // from
        + VARINT_U64 // robots' length
        + robots.saturating_mul(VARINT_U32 + robot_record_max())
        + VARINT_U64 // tasks' length
        + tasks.saturating_mul(VARINT_U32 + task_record_max());
    reply.saturating_mul(2).max(MIN_MESSAGE_LIMIT)
}

const VARINT_U32: usize = 5;
const VARINT_U64: usize = 10;

/// The largest encoding of a robot record: every varint at its longest.
fn robot_record_max() -> usize {
    let worst = RobotRecord {
        target: Some(Target::Task(u32::MAX)),
        departure: f64::MAX,
        arrival: f64::MAX,
        dest: Point::new(f64::MAX, f64::MAX),
        range_after: f64::MAX,
        payload: u32::MAX,
        retired: true,
        stamp: Stamp {
            time: f64::MAX,
            event: i64::MIN,
        },
    };
    postcard::experimental::serialized_size(&worst).unwrap_or(usize::MAX / 4)
}

/// The largest encoding of a task record.
fn task_record_max() -> usize {
    let worst = TaskRecord {
        remaining: u32::MAX,
        observed_at: f64::MAX,
        stamp: Stamp {
            time: f64::MAX,
            event: i64::MIN,
        },
    };
    postcard::experimental::serialized_size(&worst).unwrap_or(usize::MAX / 4)
}

/// The message in `bytes`, or why they are not one of `auth`'s run. The tag is checked (in
/// constant time) after the body parses, against the sender the body names.
pub fn decode(auth: &Auth, bytes: &[u8]) -> Result<Msg, WireError> {
    let msg = peek(bytes)?;
    auth.tag(msg.sender(), &bytes[HEADER_LEN..])
        .verify_slice(&bytes[2..HEADER_LEN])
        .map_err(|_| WireError::Tag)?;
    Ok(msg)
}

/// The message in `bytes` without checking its tag: for tools and tests that look at traffic
/// (anyone on the router can read it; only the key makes it count).
pub fn peek(bytes: &[u8]) -> Result<Msg, WireError> {
    if bytes.len() < HEADER_LEN {
        return Err(WireError::Short(bytes.len()));
    }
    let found = u16::from_le_bytes([bytes[0], bytes[1]]);
    if found != WIRE_VERSION {
        return Err(WireError::Version { found });
    }
    let (msg, rest) = postcard::take_from_bytes::<Msg>(&bytes[HEADER_LEN..])
        .map_err(|e| WireError::Body(e.to_string()))?;
    if !rest.is_empty() {
        return Err(WireError::Trailing(rest.len()));
    }
    Ok(msg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mrta_common::rng::{StableRng, Stream};
    use mrta_common::world::TaskArrival;

    /// The key 00 01 02 .. 1f, run "golden".
    fn auth() -> Auth {
        let mut key = [0u8; 32];
        for (i, b) in key.iter_mut().enumerate() {
            *b = i as u8;
        }
        Auth::new(RunKey(key), "golden")
    }

    fn enc(msg: &Msg) -> Vec<u8> {
        encode(&auth(), msg)
    }

    fn dec(bytes: &[u8]) -> Result<Msg, WireError> {
        decode(&auth(), bytes)
    }

    fn samples() -> Vec<Msg> {
        vec![
            Msg::Call {
                index: 7,
                robot: 3,
                snapshot: 5,
                events: vec![(0, 4), (300, 301)],
            },
            Msg::Event {
                event: Event {
                    index: 300,
                    time: 1.0,
                    robot: 2,
                    task_arrival: Some(TaskArrival {
                        task: 4,
                        delivered: 2,
                        remaining: 0,
                    }),
                    wait_until: None,
                    released: 3,
                    release_pending: true,
                    failed: 2,
                },
                from: vec![0, 5],
                keep: 250,
                rescued: Delta::default(),
            },
            Msg::Reply {
                index: 1,
                from: 1,
                delta: Delta {
                    robots: vec![(
                        0,
                        RobotRecord {
                            target: Some(Target::Task(2)),
                            departure: 0.0,
                            arrival: 2.0,
                            dest: Point::new(0.5, -1.0),
                            range_after: 4.0,
                            payload: 6,
                            retired: false,
                            stamp: Stamp::INITIAL,
                        },
                    )],
                    tasks: vec![(
                        9,
                        TaskRecord {
                            remaining: 3,
                            observed_at: 0.25,
                            stamp: Stamp::new(0.25, 2),
                        },
                    )],
                },
            },
            Msg::Choice {
                index: 9,
                robot: 1,
                action: Action::Wait { until: 3.0 },
                seconds: 0.5,
                fallback: false,
            },
            Msg::Choice {
                index: 10,
                robot: 1,
                action: Action::Task(17),
                seconds: 0.0,
                fallback: true,
            },
            Msg::Stop {
                error: Some("x".into()),
            },
            Msg::Bye {
                robot: 4,
                policy: "expert".into(),
                fallbacks: 2,
                stats: NodeStats {
                    messages: 1,
                    bytes: 2,
                    decisions: 3,
                    max_rss_kib: 300,
                    refused: 7,
                    largest: 1000,
                },
            },
            Msg::Hello {
                robot: 5,
                policy: "expert".into(),
                scenario: "ab".into(),
                seed: 300,
            },
            Msg::Release {
                task: 5,
                time: 2.5,
                x: 0.5,
                y: -1.0,
                demand: 3,
                deadline: 300.0,
            },
            Msg::Fail {
                robot: 3,
                time: 20.0,
                x: 0.25,
                y: 0.5,
            },
            Msg::Rescue {
                index: 4,
                from: 2,
                delta: Delta::default(),
            },
        ]
    }

    #[test]
    fn every_message_round_trips() {
        for msg in samples() {
            assert_eq!(dec(&enc(&msg)), Ok(msg.clone()), "{}", msg.kind());
        }
    }

    /// The format is pinned: if this test fails, the encoding changed, and WIRE_VERSION must be
    /// bumped along with these bytes.
    #[test]
    fn golden_bytes() {
        // The body after the version and the tag.
        let hex = |m: &Msg| -> String {
            let bytes = enc(m);
            assert_eq!(&bytes[..2], &[9, 0], "version 9, little endian");
            bytes[HEADER_LEN..]
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect()
        };
        let s = samples();
        // Variant 1 (Call), index 7, robot 3, snapshot 5, events
        // [(0, 4), (300 = ac 02, 301 = ad 02)].
        assert_eq!(hex(&s[0]), "01070305020004ac02ad02");
        // Variant 0 (Event): index 300 (varint ac 02), time 1.0, robot 2, Some(task 4,
        // delivered 2, remaining 0), wait_until None, 3 releases before it, one pending
        // (version 8), 2 failures before it (version 9), from [0, 5], keep 250 (fa 01), no
        // records rescued (two empty lists, version 9).
        assert_eq!(
            hex(&s[1]),
            "00ac02000000000000f03f020104020000030102020005fa010000"
        );
        // Variant 2 (Reply): index 1, from 1, one robot record (robot 0: Some(Task(2)),
        // departure 0, arrival 2, dest (0.5, -1), range 4, payload 6, not retired, stamp
        // (0, -1) with -1 zigzagged to 01), one task record (task 9: 3 left at 0.25, (0.25, 2)).
        assert_eq!(
            hex(&s[2]),
            concat!(
                "020101010001010200000000000000000000000000000040000000000000e03f0000",
                "00000000f0bf00000000000010400600000000000000000001010903000000000000d03f",
                "000000000000d03f04",
            )
        );
        // Variant 3 (Choice): index 9, robot 1, Wait (variant 2) until 3.0, 0.5 s, no fallback;
        // then Task 17, 0 s, a fallback (version 9).
        assert_eq!(hex(&s[3]), "030901020000000000000840000000000000e03f00");
        assert_eq!(hex(&s[4]), "030a010011000000000000000001");
        // Variant 4 (Stop): Some("x").
        assert_eq!(hex(&s[5]), "04010178");
        // Variant 5 (Bye): robot 4, policy "expert" (length 6, then UTF-8), fallbacks 2, stats
        // (messages 1, bytes 2, decisions 3, RSS 300, refused 7, largest 1000).
        assert_eq!(
            hex(&s[6]),
            concat!("0504", "06657870657274", "02", "010203ac0207e807")
        );
        // Variant 6 (Hello): robot 5, policy "expert", scenario "ab", seed 300 (version 9).
        assert_eq!(hex(&s[7]), "060506657870657274026162ac02");
        // Variant 7 (Release, version 8): task 5 at 2.5 s, at (0.5, -1), demand 3, deadline
        // 300 s (f64 little endian: struct.pack('<d', v) in Python).
        assert_eq!(
            hex(&s[8]),
            "07050000000000000440000000000000e03f000000000000f0bf030000000000c07240"
        );
        // Variant 8 (Fail, version 9): robot 3 at 20 s, stopped at (0.25, 0.5).
        assert_eq!(
            hex(&s[9]),
            "08030000000000003440000000000000d03f000000000000e03f"
        );
        // Variant 9 (Rescue, version 9): event 4, for holder 2, an empty delta.
        assert_eq!(hex(&s[10]), "0904020000");
        // The tag of the Call: HMAC-SHA256 with key 00..1f over b"mrta-swarm wire 9\0", the run
        // id's length as u64 LE and its bytes ("golden"), the sender (world: u64::MAX) and the
        // body; computed with Python's hmac module.
        let tag: String = enc(&s[0])[2..HEADER_LEN]
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        assert_eq!(
            tag,
            "2431698336446c59dc81542c99228cd568c27560d294d95775c81428828e2cff"
        );
    }

    #[test]
    fn another_version_is_refused() {
        let mut bytes = enc(&samples()[0]);
        bytes[0] = 1;
        assert_eq!(dec(&bytes), Err(WireError::Version { found: 1 }));
        assert!(dec(&bytes)
            .expect_err("refused")
            .to_string()
            .contains("wire version 1"));
    }

    #[test]
    fn trailing_bytes_and_short_messages_are_refused() {
        let mut bytes = enc(&samples()[0]);
        bytes.push(0);
        assert_eq!(dec(&bytes), Err(WireError::Trailing(1)));
        assert_eq!(dec(&[1]), Err(WireError::Short(1)));
        assert_eq!(dec(&[]), Err(WireError::Short(0)));
        let mut body = WIRE_VERSION.to_le_bytes().to_vec();
        body.extend([0; TAG_LEN]);
        body.push(99);
        assert!(matches!(dec(&body), Err(WireError::Body(_))));
    }

    /// Garbage never panics: random bytes, and every truncation and single-byte corruption of
    /// real messages, decode to a message or an error.
    #[test]
    fn garbage_never_panics() {
        let mut rng = StableRng::new(5, Stream::Robot(0));
        for len in 0..200 {
            let mut bytes: Vec<u8> = (0..len).map(|_| rng.below(256) as u8).collect();
            if len >= 2 {
                bytes[..2].copy_from_slice(&WIRE_VERSION.to_le_bytes());
            }
            let _ = dec(&bytes);
        }
        for msg in samples() {
            let bytes = enc(&msg);
            for cut in 0..bytes.len() {
                assert!(dec(&bytes[..cut]).is_err());
            }
            for at in 2..bytes.len() {
                for v in [0u8, 1, 0x7f, 0x80, 0xff] {
                    let mut b = bytes.clone();
                    if b[at] == v {
                        continue;
                    }
                    b[at] = v;
                    // Any change to the tag or the body: never accepted as the message.
                    assert!(dec(&b).is_err(), "{} corrupted at byte {at}", msg.kind());
                }
            }
        }
        // A huge announced length must not allocate it.
        let mut bytes = WIRE_VERSION.to_le_bytes().to_vec();
        bytes.extend([0; TAG_LEN]);
        bytes.extend([2, 1, 1, 0xff, 0xff, 0xff, 0xff, 0x0f]);
        assert!(dec(&bytes).is_err());
    }

    /// A message sealed for another run, with another key, or claiming another sender is
    /// refused; `peek` reads any well-formed message without the key.
    #[test]
    fn the_tag_binds_key_run_and_sender() {
        let call = samples().remove(0);
        let bytes = enc(&call);
        let other_run = Auth::new(RunKey(auth().key.0), "golden2");
        assert_eq!(decode(&other_run, &bytes), Err(WireError::Tag));
        let other_key = Auth::new(RunKey([9; 32]), "golden");
        assert_eq!(decode(&other_key, &bytes), Err(WireError::Tag));
        assert_eq!(peek(&bytes), Ok(call));
        // The same body claiming robot 1 instead of robot 2: Choice names its sender.
        let choice = |robot| Msg::Choice {
            index: 3,
            robot,
            action: Action::Retire,
            seconds: 0.25,
            fallback: false,
        };
        let mut forged = enc(&choice(2));
        let body1 = enc(&choice(1));
        // Variant, index, then the robot.
        let at = HEADER_LEN + 2;
        forged[at] = body1[at];
        assert_eq!(peek(&forged), Ok(choice(1)));
        assert_eq!(dec(&forged), Err(WireError::Tag));
    }

    /// The limit holds the largest reply a scenario allows (every record of every robot and
    /// task, each at its longest), with the factor of two to spare, and not much more.
    #[test]
    fn the_message_limit_holds_the_largest_reply_twice() {
        let worst_robot = RobotRecord {
            target: Some(Target::Task(u32::MAX)),
            departure: 1e300,
            arrival: 1e300,
            dest: Point::new(-1e6, 1e6),
            range_after: 1.0,
            payload: u32::MAX,
            retired: true,
            stamp: Stamp {
                time: 1e9,
                event: i64::MIN,
            },
        };
        let worst_task = TaskRecord {
            remaining: u32::MAX,
            observed_at: 1e9,
            stamp: Stamp {
                time: 1e9,
                event: i64::MIN,
            },
        };
        for (tasks, robots) in [(3, 2), (20_000, 1000), (100_000, 10_000)] {
            // Ids at their longest too: every one of them >= 2^28 needs 5 bytes.
            let delta = Delta {
                robots: (0..robots).map(|k| (u32::MAX - k, worst_robot)).collect(),
                tasks: (0..tasks).map(|i| (u32::MAX - i, worst_task)).collect(),
            };
            let reply = Msg::Reply {
                index: u64::MAX,
                from: u32::MAX,
                delta,
            };
            let n = enc(&reply).len();
            let limit = message_limit(tasks as usize, robots as usize);
            assert!(2 * n <= limit, "{tasks}x{robots}: 2 x {n} > {limit}");
            if limit > MIN_MESSAGE_LIMIT {
                assert!(2 * n + 64 >= limit, "{tasks}x{robots}: 2 x {n} << {limit}");
            }
        }
        assert_eq!(message_limit(50, 6), MIN_MESSAGE_LIMIT);
        assert_eq!(robot_record_max(), 71);
        assert_eq!(task_record_max(), 31);
    }

    #[test]
    fn keys_read_back_from_hex_and_bad_text_is_refused() {
        let k = auth().key;
        assert_eq!(
            RunKey::from_hex(&format!(" {}\n", k.to_hex())),
            Ok(k.clone())
        );
        assert_eq!(format!("{k:?}"), "RunKey(..)", "Debug never shows the key");
        for bad in ["", "00", &"g".repeat(64), &"0".repeat(63), &"é".repeat(32)] {
            assert!(RunKey::from_hex(bad).is_err(), "{bad:?}");
        }
    }

    mod properties {
        use proptest::prelude::*;

        use super::*;

        fn action() -> impl Strategy<Value = Action> {
            prop_oneof![
                (1u32..100_001).prop_map(Action::Task),
                Just(Action::Depot),
                (0.0f64..1e9).prop_map(|until| Action::Wait { until }),
                Just(Action::Retire),
            ]
        }

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(256))]

            /// Any bytes, with this build's version in front or not: decoding never panics,
            /// and nothing without the right tag is accepted.
            #[test]
            fn arbitrary_bytes_never_panic_and_never_pass(
                body in proptest::collection::vec(any::<u8>(), 0..300),
                versioned in any::<bool>(),
            ) {
                let mut bytes = Vec::new();
                if versioned {
                    bytes.extend_from_slice(&WIRE_VERSION.to_le_bytes());
                }
                bytes.extend(body);
                let _ = peek(&bytes);
                prop_assert!(dec(&bytes).is_err());
            }

            /// Messages with arbitrary fields round-trip, and any one changed byte is refused.
            #[test]
            fn choices_and_events_round_trip_and_any_change_is_refused(
                index in any::<u64>(),
                robot in 0u32..10_000,
                act in action(),
                time in 0.0f64..1e9,
                from in proptest::collection::vec(0u32..10_000, 0..20),
                at in any::<prop::sample::Index>(),
                flip in 1u8..=255,
            ) {
                let event = Event {
                    index,
                    time,
                    robot,
                    task_arrival: None,
                    wait_until: None,
                    released: robot / 2,
                    release_pending: robot % 2 == 0,
                    failed: 0,
                };
                for msg in [
                    Msg::Choice { index, robot, action: act, seconds: time, fallback: false },
                    Msg::Event { event, from: from.clone(), keep: index / 2, rescued: Delta::default() },
                ] {
                    let mut bytes = enc(&msg);
                    prop_assert_eq!(dec(&bytes), Ok(msg.clone()));
                    let i = at.index(bytes.len());
                    bytes[i] ^= flip;
                    prop_assert!(dec(&bytes).is_err());
                }
            }
        }
    }
}
