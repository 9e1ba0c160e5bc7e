//! The offline optimum of small MRTA-CT instances (issue 15): centralised, full information,
//! communication ignored, as the CAPAM-TD paper's MINLP. An exact search of our own over the
//! sets of tasks a plan completes, pruned by an energy bound and started from the online
//! expert's episode; every plan it writes (`mrta-ct-plan/1`) is checked by replaying it under
//! the world rules. The method, why it is exact, its sizes and its limits: docs/exact.md.

pub mod expert;
pub mod plan;
pub mod search;
pub mod solve;

pub use plan::{replay, Plan, Stop, PLAN_FORMAT};
pub use solve::{solve, solve_reporting, Options, Solved};

#[cfg(test)]
mod tests;
