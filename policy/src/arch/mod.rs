//! The policy architectures, written as ONNX graphs from Rust: BiG-CAM (incentive), CapAM and
//! MLP (direct), and the expert incentive of SPEC 4.1 as a graph (a reference and a test).
//!
//! Hyperparameters come from one definition, [`Hyper`], which the trainer shares; a written
//! file records them in its `mrta.hyper` metadata. Weights are random from a seed: these files
//! are architectures to be trained, and say so in their `mrta.description`.

pub mod blocks;
pub mod expert;
pub mod nets;
pub mod ops;

use serde::{Deserialize, Serialize};
use tract_onnx::pb;

use crate::contract::{Size, TaskGraph};

/// The hyperparameters of every learned architecture.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hyper {
    /// h: embedding width.
    pub hidden: usize,
    /// K: order of the polynomial graph filters (powers L, L^2, ..., L^K, element-wise).
    pub k: usize,
    /// P: number of statistical moments (H, H^2, ..., H^P, element-wise).
    pub p: usize,
    /// Encoder layers.
    pub layers: usize,
    /// Attention heads (h must be a multiple).
    pub heads: usize,
    /// C: logits are clipped to C * tanh(x) (Kool et al.'s decoder).
    pub clip: f32,
    /// The MLP encoder's hidden width (`--arch mlp` only; the CAPAM-TD paper's MLP-RL: 512).
    /// None: h (and the files written before this field existed, whose `mrta.hyper` lacks it).
    #[serde(default)]
    pub mlp_width: Option<usize>,
}

impl Hyper {
    /// The papers' defaults (CapAM / BiG-CAM): h = 128, K = 3, P = 3, 2 layers, 8 heads, C = 10.
    pub const PAPER: Hyper = Hyper {
        hidden: 128,
        k: 3,
        p: 3,
        layers: 2,
        heads: 8,
        clip: 10.0,
        mlp_width: None,
    };

    /// Checks the combination.
    pub fn validate(&self) -> Result<(), String> {
        if self.hidden == 0 || self.k == 0 || self.p == 0 || self.layers == 0 || self.heads == 0 {
            return Err("hidden, k, p, layers and heads must be >= 1".into());
        }
        if !self.hidden.is_multiple_of(self.heads) {
            return Err(format!(
                "hidden ({}) must be a multiple of heads ({})",
                self.hidden, self.heads
            ));
        }
        if self.mlp_width == Some(0) {
            return Err("mlp_width must be >= 1".into());
        }
        if !(self.clip.is_finite() && self.clip > 0.0) {
            return Err(format!("clip must be > 0, got {}", self.clip));
        }
        Ok(())
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }
}

impl Default for Hyper {
    fn default() -> Self {
        Hyper::PAPER
    }
}

/// A learned architecture.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Arch {
    /// Incentive: GCAPS task and robot encoders, two MHA decoders (weight_mean, weight_std).
    BigCam,
    /// Residual: BiG-CAM's encoders and decoders, whose outputs are a bounded log-correction
    /// of the expert incentive (log_factor, log_factor_std); untrained, it is the expert.
    BigCamResidual,
    /// Residual, mean-neutral: as `BigCamResidual`, with each robot row's log factor centred
    /// over the crop's open tasks (the row's geometric mean weight is the expert's), so a
    /// correction re-ranks a robot's tasks without raising or lowering the robot against the
    /// rows outside the crop.
    BigCamResidualCentred,
    /// Direct: GCAPS task encoder, robot context, single-glimpse MHA decoder (scores).
    CapAm,
    /// Direct: CapAM whose depot entry is masked while the deciding robot is home and a task
    /// fed to it is feasible (ours): it never waits at the depot where it could serve, the
    /// wait that SPEC 4 makes of "no task" at home. The same parameters as `CapAm`, so a
    /// trained CapAM's weights run under it unchanged (`mrta policy resize --arch`).
    CapAmBusy,
    /// Direct: the CapAM decoder on an MLP task encoder (the CAPAM-TD paper's MLP-RL).
    Mlp,
}

impl Arch {
    pub fn name(self) -> &'static str {
        match self {
            Arch::BigCam => "bigcam",
            Arch::BigCamResidual => "bigcam-residual",
            Arch::BigCamResidualCentred => "bigcam-residual-centred",
            Arch::CapAm => "capam",
            Arch::CapAmBusy => "capam-busy",
            Arch::Mlp => "mlp",
        }
    }

    pub fn parse(s: &str) -> Option<Arch> {
        Arch::ALL.into_iter().find(|a| a.name() == s)
    }

    pub const ALL: [Arch; 6] = [
        Arch::BigCam,
        Arch::BigCamResidual,
        Arch::BigCamResidualCentred,
        Arch::CapAm,
        Arch::CapAmBusy,
        Arch::Mlp,
    ];

    /// Every name, for messages: "bigcam, bigcam-residual, ...".
    pub fn names() -> String {
        Arch::ALL.map(Arch::name).join(", ")
    }

    /// A residual incentive (a log-correction of the expert).
    pub fn is_residual(self) -> bool {
        matches!(self, Arch::BigCamResidual | Arch::BigCamResidualCentred)
    }

    /// What the architecture computes, in a phrase (for model cards).
    pub fn summary(self) -> &'static str {
        match self {
            Arch::BigCam => "BiG-CAM edge weights (GCAPS encoders, two MHA decoders)",
            Arch::BigCamResidual => "a bounded log-correction of the expert incentive",
            Arch::BigCamResidualCentred => {
                "a bounded log-correction of the expert incentive, centred per robot row"
            }
            Arch::CapAm => "CapAM's scores of the depot and each task",
            Arch::CapAmBusy => {
                "CapAM's scores, the depot's masked while the robot is home and a fed task is \
                 feasible (it never waits at home where it could serve)"
            }
            Arch::Mlp => "CapAM's decoder on an MLP task encoder",
        }
    }

    /// Whether a trained file of `self` runs under `other` with the same weights: the
    /// architectures differ by no parameter (CapAM with or without its busy mask).
    pub fn same_parameters(self, other: Arch) -> bool {
        let family = |a| match a {
            Arch::CapAm | Arch::CapAmBusy => Arch::CapAm,
            a => a,
        };
        family(self) == family(other)
    }
}

/// What to write.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArchSpec {
    pub arch: Arch,
    pub hyper: Hyper,
    pub tasks: Size,
    pub robots: Size,
    /// The task graph the network reads (`mrta.task_graph`).
    pub task_graph: TaskGraph,
    /// Seed of the random initial weights.
    pub seed: u64,
}

/// The ONNX model of an architecture with trained weights (in creation order, as the trainer
/// holds them).
pub fn build_trained(spec: &ArchSpec, weights: Vec<Vec<f32>>) -> Result<pb::ModelProto, String> {
    spec.hyper.validate()?;
    nets::build_with(spec, weights)
}

/// The ONNX model of an architecture with random weights.
pub fn build(spec: &ArchSpec) -> Result<pb::ModelProto, String> {
    spec.hyper.validate()?;
    nets::build(spec)
}
