//! The status lines the world-sim writes on its standard output for the launcher (`--status`):
//! one [`Status`] per line, written with `Display` and read back with `FromStr`.

use std::fmt;
use std::io::Write;
use std::str::FromStr;

/// One status line.
#[derive(Debug, Clone, PartialEq)]
pub enum Status {
    /// The router is open: robots may connect.
    Listening,
    /// Every robot is up; event 0 follows.
    Ready,
    /// `events` choices applied; the simulated clock is at `time`.
    Progress { events: u64, time: f64 },
    /// The drill hold (`--drill-hold`): event `event` of robot `decider` is started, its
    /// messages held (the holders it calls: `holders`) until some robot's token goes.
    Held {
        event: u64,
        decider: u32,
        holders: Vec<u32>,
    },
    /// Robot `robot` fails here, as the scenario schedules (SPEC 7.3): the launcher kills its
    /// process (SIGKILL), if it has not crashed on its own already.
    Failed { robot: u32 },
    /// The run failed (the message is on one line).
    Error(String),
}

impl fmt::Display for Status {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Status::Listening => f.write_str("listening"),
            Status::Ready => f.write_str("ready"),
            Status::Progress { events, time } => write!(f, "progress {events} {time}"),
            Status::Failed { robot } => write!(f, "failed {robot}"),
            Status::Held {
                event,
                decider,
                holders,
            } => {
                write!(f, "held {event} {decider}")?;
                for h in holders {
                    write!(f, " {h}")?;
                }
                Ok(())
            }
            Status::Error(e) => write!(f, "error {}", e.replace(['\n', '\r'], " ")),
        }
    }
}

/// A line that is not a status line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("not a world-sim status line: {0:?}")]
pub struct NotStatus(pub String);

impl FromStr for Status {
    type Err = NotStatus;

    fn from_str(line: &str) -> Result<Self, Self::Err> {
        let bad = || NotStatus(line.to_string());
        let (word, rest) = line.split_once(' ').unwrap_or((line, ""));
        match word {
            "listening" if rest.is_empty() => Ok(Status::Listening),
            "ready" if rest.is_empty() => Ok(Status::Ready),
            "progress" => {
                let (events, time) = rest.split_once(' ').ok_or_else(bad)?;
                Ok(Status::Progress {
                    events: events.parse().map_err(|_| bad())?,
                    time: time.parse().map_err(|_| bad())?,
                })
            }
            "held" => {
                let mut n = rest.split(' ').map(str::parse::<u64>);
                let mut next = || n.next().and_then(Result::ok).ok_or_else(bad);
                let event = next()?;
                let decider = u32::try_from(next()?).map_err(|_| bad())?;
                let holders = rest
                    .split(' ')
                    .skip(2)
                    .map(|h| h.parse::<u32>().map_err(|_| bad()))
                    .collect::<Result<_, _>>()?;
                Ok(Status::Held {
                    event,
                    decider,
                    holders,
                })
            }
            "failed" => Ok(Status::Failed {
                robot: rest.parse().map_err(|_| bad())?,
            }),
            "error" => Ok(Status::Error(rest.to_string())),
            _ => Err(bad()),
        }
    }
}

/// Where the world-sim says its status: standard output when `--status` is given, nowhere
/// otherwise.
#[derive(Debug, Clone, Copy)]
pub struct StatusOut(pub bool);

impl StatusOut {
    pub fn say(&self, status: &Status) {
        if self.0 {
            let mut out = std::io::stdout().lock();
            let _ = writeln!(out, "{status}");
            let _ = out.flush();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_status_reads_back_as_written() {
        for s in [
            Status::Listening,
            Status::Ready,
            Status::Progress {
                events: 12,
                time: 123.456789012345,
            },
            Status::Failed { robot: 7 },
            Status::Held {
                event: 12,
                decider: 3,
                holders: vec![0, 5],
            },
            Status::Held {
                event: 0,
                decider: 1,
                holders: vec![],
            },
            Status::Error("robot 3 left the run".to_string()),
        ] {
            assert_eq!(s.to_string().parse::<Status>(), Ok(s.clone()), "{s}");
        }
    }

    #[test]
    fn an_error_stays_on_one_line_and_junk_is_refused() {
        let s = Status::Error("a\nb".to_string());
        assert_eq!(s.to_string(), "error a b");
        for junk in [
            "",
            "progress",
            "progress x 1",
            "ready now",
            "hello",
            "failed",
            "failed -1",
        ] {
            assert!(junk.parse::<Status>().is_err(), "{junk:?}");
        }
    }
}
