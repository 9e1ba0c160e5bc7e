//! The critic (value head): a small MLP over a fixed-size summary of a decision.

use super::rollout::mix;
use crate::data::Sample;
use candle_core::{DType, Device, Tensor, Var};
use mrta_policy::contract::{Input, ROBOT_FEATURES, TASK_FEATURES};

/// Width of the critic's input.
pub const SUMMARY: usize = 19;
pub(crate) const WIDTH: usize = 64;

/// What the critic sees of a decision (fixed size whatever T and R): the mean features of the
/// real task rows (x, y, slack / alpha, outstanding / capacity: 4), the share of task rows that
/// are real (1) and of entries allowed by the action mask (1), the deciding robot's features
/// (5), the mean features of the real robot rows (5), the share of robot rows that are real (1)
/// and the depot (2).
pub fn summary(s: &Sample, t: usize, r: usize) -> [f32; SUMMARY] {
    let at = |i: Input| s.input(i);
    let (tf, tm) = (at(Input::TaskFeatures), at(Input::TaskMask));
    let (rf, rm) = (at(Input::RobotFeatures), at(Input::RobotMask));
    let (depot, am) = (at(Input::Depot), at(Input::ActionMask));
    let mut out = [0.0f32; SUMMARY];
    let nt: f32 = tm.iter().sum();
    for j in 0..t {
        for f in 0..TASK_FEATURES {
            out[f] += tm[j] * tf[j * TASK_FEATURES + f] / nt.max(1.0);
        }
    }
    out[4] = nt / t.max(1) as f32;
    out[5] = am.iter().sum::<f32>() / (t + 1) as f32;
    out[6..6 + ROBOT_FEATURES].copy_from_slice(&rf[..ROBOT_FEATURES]);
    let nr: f32 = rm.iter().sum();
    for j in 0..r {
        for f in 0..ROBOT_FEATURES {
            out[11 + f] += rm[j] * rf[j * ROBOT_FEATURES + f] / nr.max(1.0);
        }
    }
    out[16] = nr / r.max(1) as f32;
    out[17] = depot[0];
    out[18] = depot[1];
    out
}

/// The value head: an MLP over [`summary`].
#[derive(Debug)]
pub struct Critic {
    pub params: Vec<Var>,
}

impl Critic {
    /// Uniform(-1/sqrt(fan_in), 1/sqrt(fan_in)) weights from `seed`, zero biases.
    pub fn new(seed: u64) -> anyhow::Result<Critic> {
        let dev = &Device::Cpu;
        let mut params = Vec::new();
        let mut j = 0u64;
        for (fan_in, fan_out) in [(SUMMARY, WIDTH), (WIDTH, WIDTH), (WIDTH, 1)] {
            let bound = 1.0 / (fan_in as f64).sqrt();
            let w: Vec<f32> = (0..fan_in * fan_out)
                .map(|_| {
                    j += 1;
                    let u = (mix(seed, 0x00C8_171C, j) >> 11) as f64 / (1u64 << 53) as f64;
                    ((2.0 * u - 1.0) * bound) as f32
                })
                .collect();
            params.push(Var::from_vec(w, (fan_in, fan_out), dev)?);
            params.push(Var::zeros((1, fan_out), DType::F32, dev)?);
        }
        Ok(Critic { params })
    }

    pub fn with_weights(weights: &[Vec<f32>]) -> anyhow::Result<Critic> {
        let c = Critic::new(0)?;
        anyhow::ensure!(
            weights.len() == c.params.len(),
            "critic weights: {} tensors",
            weights.len()
        );
        for (p, w) in c.params.iter().zip(weights) {
            anyhow::ensure!(p.elem_count() == w.len(), "critic weights: bad tensor size");
            p.set(&Tensor::from_slice(w, p.dims(), &Device::Cpu)?)?;
        }
        Ok(c)
    }

    pub fn weights(&self) -> anyhow::Result<Vec<Vec<f32>>> {
        self.params
            .iter()
            .map(|p| Ok(p.as_tensor().flatten_all()?.to_vec1::<f32>()?))
            .collect()
    }

    /// Values of summaries `x` [B, SUMMARY]: [B].
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let p = |i: usize| self.params[i].as_tensor();
        let h = x.matmul(p(0))?.broadcast_add(p(1))?.tanh()?;
        let h = h.matmul(p(2))?.broadcast_add(p(3))?.tanh()?;
        h.matmul(p(4))?.broadcast_add(p(5))?.squeeze(1)
    }
}
