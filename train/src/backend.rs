//! The trainer's backend of [`Ops`]: the architectures of `mrta_policy::arch::nets`, computed
//! with candle tensors (CPU, f32) so they can be differentiated. The same definition writes the
//! ONNX file, so [`Net::export`] gives tract the network that was trained.

use std::collections::HashMap;

use candle_core::{DType, Device, Tensor, Var, D};
use mrta_policy::arch::nets;
use mrta_policy::arch::ops::Ops;
use mrta_policy::arch::{build_trained, ArchSpec};
use mrta_policy::contract::Kind;
use mrta_policy::tract_onnx::pb;
use mrta_policy::writer::{Dim, InitRng};

pub use candle_core::Error as CandleError;
type Result<T> = candle_core::Result<T>;

/// One forward pass: inputs by name, the parameters, the outputs by name.
struct Pass<'a> {
    inputs: &'a HashMap<&'static str, Tensor>,
    params: &'a mut Vec<Var>,
    cursor: usize,
    rng: &'a mut InitRng,
    outputs: HashMap<String, Tensor>,
}

impl<'a> Pass<'a> {
    /// A pass from the first parameter (created from `rng` where `params` has none yet).
    fn new(
        inputs: &'a HashMap<&'static str, Tensor>,
        params: &'a mut Vec<Var>,
        rng: &'a mut InitRng,
    ) -> Self {
        Pass {
            inputs,
            params,
            cursor: 0,
            rng,
            outputs: HashMap::new(),
        }
    }
}

fn axis(a: &Tensor, axis: i64) -> usize {
    if axis < 0 {
        (a.rank() as i64 + axis) as usize
    } else {
        axis as usize
    }
}

impl Ops for Pass<'_> {
    type V = Tensor;
    type Error = CandleError;

    fn input(&mut self, name: &str, _dims: &[Dim]) -> Result<Tensor> {
        self.inputs
            .get(name)
            .cloned()
            .ok_or_else(|| CandleError::Msg(format!("the batch has no input {name:?}")))
    }
    fn output(&mut self, v: &Tensor, name: &str, _dims: &[Dim]) -> Result<()> {
        self.outputs.insert(name.to_string(), v.clone());
        Ok(())
    }
    fn param(&mut self, shape: &[usize], bound: f32) -> Result<Tensor> {
        if self.cursor == self.params.len() {
            let n: usize = shape.iter().product();
            let data: Vec<f32> = (0..n).map(|_| self.rng.uniform(bound)).collect();
            self.params
                .push(Var::from_vec(data, shape.to_vec(), &Device::Cpu)?);
        }
        let p = &self.params[self.cursor];
        if p.dims() != shape {
            return Err(CandleError::Msg(format!(
                "parameter {} has shape {:?}, the architecture asks {shape:?}",
                self.cursor,
                p.dims()
            )));
        }
        self.cursor += 1;
        Ok(p.as_tensor().clone())
    }
    fn add(&mut self, a: &Tensor, b: &Tensor) -> Result<Tensor> {
        a.broadcast_add(b)
    }
    fn mul(&mut self, a: &Tensor, b: &Tensor) -> Result<Tensor> {
        a.broadcast_mul(b)
    }
    fn div(&mut self, a: &Tensor, b: &Tensor) -> Result<Tensor> {
        a.broadcast_div(b)
    }
    fn matmul(&mut self, a: &Tensor, b: &Tensor) -> Result<Tensor> {
        if b.rank() == 2 && a.rank() > 2 {
            // [.., N, F] @ [F, O]: one matrix product over the flattened leading axes.
            let dims = a.dims().to_vec();
            let f = dims[dims.len() - 1];
            let rows: usize = dims[..dims.len() - 1].iter().product();
            let y = a.contiguous()?.reshape((rows, f))?.matmul(b)?;
            let mut out = dims;
            let last = out.len() - 1;
            out[last] = b.dims()[1];
            y.reshape(out)
        } else {
            a.contiguous()?.broadcast_matmul(&b.contiguous()?)
        }
    }
    fn neg(&mut self, a: &Tensor) -> Result<Tensor> {
        a.neg()
    }
    fn tanh(&mut self, a: &Tensor) -> Result<Tensor> {
        a.tanh()
    }
    fn relu(&mut self, a: &Tensor) -> Result<Tensor> {
        a.relu()
    }
    fn softplus(&mut self, a: &Tensor) -> Result<Tensor> {
        // max(x, 0) + ln(1 + e^-|x|): no overflow for large |x|.
        let tail = (a.abs()?.neg()?.exp()? + 1.0)?.log()?;
        a.relu()? + tail
    }
    fn mul_scalar(&mut self, a: &Tensor, v: f32) -> Result<Tensor> {
        a.affine(f64::from(v), 0.0)
    }
    fn add_scalar(&mut self, a: &Tensor, v: f32) -> Result<Tensor> {
        a.affine(1.0, f64::from(v))
    }
    fn max_scalar(&mut self, a: &Tensor, v: f32) -> Result<Tensor> {
        a.maximum(f64::from(v))
    }
    fn concat(&mut self, parts: &[&Tensor], ax: i64) -> Result<Tensor> {
        let dim = axis(parts[0], ax);
        Tensor::cat(parts, dim)
    }
    fn reduce_sum(&mut self, a: &Tensor, axes: &[i64], keep: bool) -> Result<Tensor> {
        let dims: Vec<usize> = axes.iter().map(|&x| axis(a, x)).collect();
        if keep {
            a.sum_keepdim(dims)
        } else {
            a.sum(dims)
        }
    }
    fn unsqueeze(&mut self, a: &Tensor, axes: &[i64]) -> Result<Tensor> {
        let rank = (a.rank() + axes.len()) as i64;
        let mut dims: Vec<usize> = axes
            .iter()
            .map(|&x| {
                if x < 0 {
                    (rank + x) as usize
                } else {
                    x as usize
                }
            })
            .collect();
        dims.sort_unstable();
        let mut t = a.clone();
        for d in dims {
            t = t.unsqueeze(d)?;
        }
        Ok(t)
    }
    fn reshape(&mut self, a: &Tensor, shape: &[i64]) -> Result<Tensor> {
        let total = a.elem_count();
        let mut dims: Vec<usize> = Vec::with_capacity(shape.len());
        let mut hole = None;
        for (i, &s) in shape.iter().enumerate() {
            match s {
                0 => dims.push(a.dims()[i]),
                -1 => {
                    hole = Some(i);
                    dims.push(1);
                }
                s => dims.push(s as usize),
            }
        }
        if let Some(i) = hole {
            let known: usize = dims.iter().product();
            dims[i] = total / known.max(1);
        }
        a.contiguous()?.reshape(dims)
    }
    fn transpose(&mut self, a: &Tensor, perm: &[i64]) -> Result<Tensor> {
        let perm: Vec<usize> = perm.iter().map(|&p| p as usize).collect();
        a.permute(perm)
    }
    fn slice(&mut self, a: &Tensor, ax: i64, start: i64, end: i64) -> Result<Tensor> {
        // `end` past the axis means its end (as ONNX's Slice).
        let dim = axis(a, ax);
        let end = end.min(a.dim(dim)? as i64);
        a.narrow(dim, start as usize, (end - start) as usize)
    }
    fn softmax_last(&mut self, a: &Tensor) -> Result<Tensor> {
        let m = a.max_keepdim(D::Minus1)?.detach();
        let e = a.broadcast_sub(&m)?.exp()?;
        let s = e.sum_keepdim(D::Minus1)?;
        e.broadcast_div(&s)
    }
    fn log_softmax_last(&mut self, a: &Tensor) -> Result<Tensor> {
        let m = a.max_keepdim(D::Minus1)?.detach();
        let z = a.broadcast_sub(&m)?;
        let lse = z.exp()?.sum_keepdim(D::Minus1)?.log()?;
        z.broadcast_sub(&lse)
    }
}

/// A trainable network of one architecture: its spec and its parameters, in creation order.
pub struct Net {
    pub spec: ArchSpec,
    pub params: Vec<Var>,
    pub kind: Kind,
}

impl std::fmt::Debug for Net {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Net")
            .field("spec", &self.spec)
            .field("params", &self.params.len())
            .finish()
    }
}

/// Zero inputs of batch 1 for the fixed sizes `t` x `r` (enough to create the parameters).
fn dummy_inputs(t: usize, r: usize) -> Result<HashMap<&'static str, Tensor>> {
    use mrta_policy::contract::{ROBOT_FEATURES, TASK_FEATURES};
    let dev = &Device::Cpu;
    let z = |dims: &[usize]| Tensor::zeros(dims.to_vec(), DType::F32, dev);
    let o = |dims: &[usize]| Tensor::ones(dims.to_vec(), DType::F32, dev);
    Ok(HashMap::from([
        ("task_features", z(&[1, t, TASK_FEATURES])?),
        ("task_graph", z(&[1, t, t])?),
        ("task_mask", o(&[1, t])?),
        ("robot_features", z(&[1, r, ROBOT_FEATURES])?),
        ("robot_graph", z(&[1, r, r])?),
        ("robot_mask", o(&[1, r])?),
        ("depot", z(&[1, 2])?),
        ("action_mask", o(&[1, t + 1])?),
    ]))
}

impl Net {
    /// The network of `spec` with its initial weights: the same values the ONNX writer draws
    /// for `spec.seed`, so an untrained export equals `mrta policy write` for that seed.
    pub fn new(spec: ArchSpec) -> anyhow::Result<Net> {
        spec.hyper.validate().map_err(anyhow::Error::msg)?;
        let mut params = Vec::new();
        let mut rng = InitRng::new(spec.seed);
        let inputs = dummy_inputs(3, 2)?;
        let mut pass = Pass::new(&inputs, &mut params, &mut rng);
        let kind = nets::forward(&mut pass, &spec)?;
        Ok(Net { spec, params, kind })
    }

    /// A network of `spec` with the given parameter values (creation order).
    pub fn with_weights(spec: ArchSpec, weights: &[Vec<f32>]) -> anyhow::Result<Net> {
        let net = Net::new(spec)?;
        anyhow::ensure!(
            weights.len() == net.params.len(),
            "{} parameter tensors given, the architecture has {}",
            weights.len(),
            net.params.len()
        );
        for (i, (p, w)) in net.params.iter().zip(weights).enumerate() {
            anyhow::ensure!(
                p.elem_count() == w.len(),
                "parameter {i} has {} values, {} given",
                p.elem_count(),
                w.len()
            );
            p.set(&Tensor::from_slice(w, p.dims(), &Device::Cpu)?)?;
        }
        Ok(net)
    }

    /// The outputs by name for a batch of inputs ([B, ..] each, f32).
    pub fn forward(
        &mut self,
        inputs: &HashMap<&'static str, Tensor>,
    ) -> anyhow::Result<HashMap<String, Tensor>> {
        let mut rng = InitRng::new(self.spec.seed);
        let count = self.params.len();
        let mut pass = Pass::new(inputs, &mut self.params, &mut rng);
        nets::forward(&mut pass, &self.spec)?;
        anyhow::ensure!(
            pass.cursor == count && pass.params.len() == count,
            "the architecture used {} parameters, the network has {count}",
            pass.cursor
        );
        Ok(pass.outputs)
    }

    /// The parameter values, in creation order.
    pub fn weights(&self) -> anyhow::Result<Vec<Vec<f32>>> {
        self.params
            .iter()
            .map(|p| Ok(p.as_tensor().flatten_all()?.to_vec1::<f32>()?))
            .collect()
    }

    /// Number of scalar parameters.
    pub fn parameter_count(&self) -> usize {
        self.params.iter().map(|p| p.elem_count()).sum()
    }

    /// The ONNX model of this network (contract metadata from the writer; callers add the
    /// model card with `mrta_policy::writer::set_meta`).
    pub fn export(&self) -> anyhow::Result<pb::ModelProto> {
        build_trained(&self.spec, self.weights()?).map_err(anyhow::Error::msg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mrta_policy::arch::{blocks, Hyper};

    /// The GCAPS encoder as the graph computes it (one definition for candle and the ONNX
    /// writer) against its formula computed here by loops in f64:
    /// `H' = tanh(H W_s + b + sum_{k, p} (L∘k)(H∘p) W_kp)`, L∘k with diagonal D^k and
    /// off-diagonal (-A)∘k, A the graph over the real rows' count. A change of how the graph
    /// stacks the filters or orders Y's rows (which the ONNX file and the trainer share, so
    /// their parity tests cannot see it) fails here.
    #[test]
    fn the_gcaps_graph_computes_its_formula() -> Result<()> {
        let (n, f_in) = (5usize, 3usize);
        let hp = Hyper {
            hidden: 4,
            heads: 2,
            k: 3,
            p: 3,
            layers: 2,
            ..Hyper::PAPER
        };
        let (h, kk, pp) = (hp.hidden, hp.k, hp.p);
        let dev = &Device::Cpu;
        let x: Vec<f32> = (0..n * f_in)
            .map(|i| ((i * 37 % 11) as f32 - 5.0) / 7.0)
            .collect();
        let mut adj = vec![0f32; n * n];
        for i in 0..n {
            for j in 0..n {
                if i != j {
                    adj[i * n + j] = 1.0 / (1.0 + ((i * 3 + j * 3) % 7) as f32);
                }
            }
        }
        // The last row is padding: no edges, mask 0.
        for i in 0..n {
            adj[i * n + n - 1] = 0.0;
            adj[(n - 1) * n + i] = 0.0;
        }
        let mask: Vec<f32> = (0..n).map(|i| if i + 1 < n { 1.0 } else { 0.0 }).collect();
        let inputs = HashMap::new();
        let (mut params, mut rng) = (Vec::new(), InitRng::new(9));
        let mut pass = Pass::new(&inputs, &mut params, &mut rng);
        let xt = Tensor::from_vec(x.clone(), (1, n, f_in), dev)?;
        let at = Tensor::from_vec(adj.clone(), (1, n, n), dev)?;
        let mt = Tensor::from_vec(mask.clone(), (1, n), dev)?;
        let out = blocks::gcaps(&mut pass, &xt, f_in, &at, &mt, &hp)?;
        let got: Vec<f32> = out.flatten_all()?.to_vec1()?;
        let p: Vec<Vec<f64>> = params
            .iter()
            .map(|v| {
                let v: Vec<f32> = v.as_tensor().flatten_all()?.to_vec1()?;
                Ok(v.into_iter().map(f64::from).collect())
            })
            .collect::<Result<_>>()?;
        // Parameters in creation order: embedding W, b; per layer W_y [P h, K h], W_s, b_s.
        assert_eq!(p.len(), 2 + 3 * hp.layers);
        let real = mask.iter().sum::<f32>() as f64;
        let a: Vec<f64> = adj.iter().map(|&v| f64::from(v) / real).collect();
        let d: Vec<f64> = (0..n).map(|i| (0..n).map(|j| a[i * n + j]).sum()).collect();
        let l_pow = |k: usize, i: usize, j: usize| {
            if i == j {
                d[i].powi(k as i32)
            } else {
                (-a[i * n + j]).powi(k as i32)
            }
        };
        let mut hcur: Vec<f64> = (0..n * h)
            .map(|at| {
                let (i, c) = (at / h, at % h);
                p[1][c]
                    + (0..f_in)
                        .map(|f| f64::from(x[i * f_in + f]) * p[0][f * h + c])
                        .sum::<f64>()
            })
            .collect();
        for layer in 0..hp.layers {
            let (wy, ws, bs) = (&p[2 + 3 * layer], &p[3 + 3 * layer], &p[4 + 3 * layer]);
            let mut next = vec![0f64; n * h];
            for i in 0..n {
                for c in 0..h {
                    let mut s = bs[c];
                    for e in 0..h {
                        s += hcur[i * h + e] * ws[e * h + c];
                    }
                    for k in 1..=kk {
                        for j in 0..n {
                            let lk = l_pow(k, i, j);
                            for q in 1..=pp {
                                for e in 0..h {
                                    let w = wy[((q - 1) * h + e) * (kk * h) + (k - 1) * h + c];
                                    s += lk * hcur[j * h + e].powi(q as i32) * w;
                                }
                            }
                        }
                    }
                    next[i * h + c] = s.tanh();
                }
            }
            hcur = next;
        }
        assert_eq!(got.len(), hcur.len());
        for (g, want) in got.iter().zip(&hcur) {
            assert!(
                (f64::from(*g) - want).abs() < 1e-5,
                "{got:?} against {hcur:?}"
            );
        }
        Ok(())
    }
}
