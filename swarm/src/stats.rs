//! What a swarm run measured (wall clock, messages, memory) and what each robot reported about
//! itself. Nothing here enters a decision or the result file's decision log.

use serde::{Deserialize, Serialize};

use crate::wire::NodeStats;

/// What a swarm run measured, the world-sim's figures and each robot's report.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SwarmStats {
    /// From the router's session being open to every robot's liveliness token.
    pub robots_ready_seconds: f64,
    /// From event 0 to the last choice.
    pub episode_seconds: f64,
    pub events: u64,
    /// Messages and bytes the world-sim sent (events, calls, stops).
    pub world_messages: u64,
    pub world_bytes: u64,
    /// Messages on the world's key it refused: bad tag, garbage, not fitting the protocol.
    pub world_refused: u64,
    /// The largest message the world-sim sent, in bytes.
    pub world_largest: u64,
    /// Times a robot declared failed showed up again and was told to stop (fenced).
    #[serde(default)]
    pub fenced: u64,
    /// Each decision's compute time in seconds, robot by robot (from their choices).
    pub decide_seconds: Vec<Vec<f64>>,
    /// What each robot reported when it left; `None` for a robot that did not.
    pub robots: Vec<Option<NodeStats>>,
}

impl SwarmStats {
    /// Every message of the run: the world's and the robots'.
    pub fn messages(&self) -> u64 {
        self.world_messages
            + self
                .robots
                .iter()
                .flatten()
                .map(|s| s.messages)
                .sum::<u64>()
    }
    pub fn bytes(&self) -> u64 {
        self.world_bytes + self.robots.iter().flatten().map(|s| s.bytes).sum::<u64>()
    }
    /// Every message refused: the world's and the robots' counts.
    pub fn refused(&self) -> u64 {
        self.world_refused + self.robots.iter().flatten().map(|s| s.refused).sum::<u64>()
    }
    /// The largest robot-node peak RSS, KiB.
    pub fn max_robot_rss_kib(&self) -> u64 {
        self.robots
            .iter()
            .flatten()
            .map(|s| s.max_rss_kib)
            .max()
            .unwrap_or(0)
    }
    /// Every decision's compute time, robot by robot.
    pub fn decision_seconds(&self) -> Vec<f64> {
        self.decide_seconds.iter().flatten().copied().collect()
    }
    /// The largest message of the run, any sender's, in bytes.
    pub fn largest_message(&self) -> u64 {
        self.robots
            .iter()
            .flatten()
            .map(|s| s.largest)
            .fold(self.world_largest, u64::max)
    }
}

/// What a robot said about itself when it left (its Bye): what the result file needs from it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RobotReport {
    /// The name of the policy it ran (`expert`, `onnx:NAME sha256:..`, ...).
    pub policy: String,
    /// Its decisions that fell back to the expert rule.
    pub fallbacks: u64,
}
