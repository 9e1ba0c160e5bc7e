//! The functional core of mrta-swarm: the MRTA-CT world of docs/spec.md, what each robot knows,
//! the decision rules, the bipartite matching, and the local engine that ties them together.
//!
//! Nothing on the decision path performs I/O or reads a clock: time is the simulated time the
//! world hands in, randomness comes from generators seeded from the run's seed and the robot
//! id. Two modules are the exceptions, kept apart for that reason: `files` (reading a scenario,
//! writing an output whole) and `measure` (the one clock, timing decisions for reports).

pub mod channel;
pub mod decision;
pub mod env;
pub mod files;
pub mod geom;
pub mod knowledge;
pub mod local;
pub mod lookahead;
pub mod markup;
pub mod matching;
pub mod measure;
pub mod preset;
pub mod result;
pub mod rng;
pub mod robot;
pub mod scenario;
pub mod topology;
pub mod variant;
pub mod world;

pub use geom::Point;
pub use scenario::Scenario;
