//! ONNX policies for MRTA-CT robots, run with tract (docs/policy-contract.md, contract 1).
//!
//! - [`spec::PolicySpec`] parses `--policy` (`expert`, `feas-rnd`, a `.onnx` file, or a
//!   per-robot `.json` config), loads each file once per process and gives each robot its
//!   [`mrta_common::decision::Policy`].
//! - [`model::LoadedModel`] checks a file against the contract ([`contract`]) and optimises it.
//! - [`features`] builds the vocabulary's inputs from a robot's knowledge; [`onnx_policy`]
//!   turns the outputs into a decision through the core's tie-break and matching.
//! - [`arch`] writes the architectures (BiG-CAM, CapAM, MLP, the expert incentive) with
//!   [`writer`]; [`tools`] implements `mrta policy inspect` and `mrta policy write`.

pub mod arch;
pub mod cli;
pub mod contract;
pub mod features;
pub mod model;
pub mod onnx_policy;
pub mod spec;
pub mod td;
pub mod tools;
pub mod writer;

pub use model::LoadedModel;
pub use onnx_policy::Sampling;
pub use spec::PolicySpec;

#[cfg(test)]
mod tests;

/// The tract build this crate runs policies with (for tools and tests that feed a plan).
pub use tract_onnx;
