//! Adam (Kingma & Ba) with global gradient-norm clipping, its moments kept as plain vectors so
//! that a checkpoint holds the whole optimiser and a resumed run continues the same run.

use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};
use serde::{Deserialize, Serialize};

/// The optimiser's state, one moment pair per parameter (creation order).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Adam {
    pub lr: f64,
    pub step: u64,
    pub m: Vec<Vec<f32>>,
    pub v: Vec<Vec<f32>>,
    /// Gradients are scaled down to this global L2 norm when larger.
    pub clip: f64,
}

const B1: f64 = 0.9;
const B2: f64 = 0.999;
const EPS: f64 = 1e-8;

impl Adam {
    pub fn new(lr: f64, params: &[Var]) -> Self {
        Adam {
            lr,
            step: 0,
            m: params.iter().map(|p| vec![0.0; p.elem_count()]).collect(),
            v: params.iter().map(|p| vec![0.0; p.elem_count()]).collect(),
            clip: 1.0,
        }
    }

    /// One update from `grads`; returns the gradient norm before clipping.
    pub fn step(&mut self, params: &[Var], grads: &GradStore) -> candle_core::Result<f64> {
        let gs: Vec<Option<Vec<f32>>> = params
            .iter()
            .map(|p| {
                grads
                    .get(p.as_tensor())
                    .map(|g| g.flatten_all()?.to_vec1::<f32>())
                    .transpose()
            })
            .collect::<candle_core::Result<_>>()?;
        let norm = gs
            .iter()
            .flatten()
            .flat_map(|g| g.iter())
            .map(|&x| f64::from(x) * f64::from(x))
            .sum::<f64>()
            .sqrt();
        let scale = if norm.is_finite() && norm > self.clip {
            self.clip / norm
        } else {
            1.0
        };
        if !norm.is_finite() {
            // A non-finite gradient would poison the weights: skip the update.
            return Ok(norm);
        }
        self.step += 1;
        let t = self.step as i32;
        let (c1, c2) = (1.0 - B1.powi(t), 1.0 - B2.powi(t));
        for (k, (p, g)) in params.iter().zip(&gs).enumerate() {
            let Some(g) = g else { continue };
            let mut w = p.as_tensor().flatten_all()?.to_vec1::<f32>()?;
            let (m, v) = (&mut self.m[k], &mut self.v[k]);
            for i in 0..w.len() {
                let gi = f64::from(g[i]) * scale;
                let mi = B1 * f64::from(m[i]) + (1.0 - B1) * gi;
                let vi = B2 * f64::from(v[i]) + (1.0 - B2) * gi * gi;
                m[i] = mi as f32;
                v[i] = vi as f32;
                let upd = self.lr * (mi / c1) / ((vi / c2).sqrt() + EPS);
                w[i] = (f64::from(w[i]) - upd) as f32;
            }
            p.set(&Tensor::from_vec(w, p.dims(), p.device())?)?;
        }
        Ok(norm)
    }
}
