//! The operations the architectures are written in, as a trait with two backends: the ONNX
//! writer ([`GraphBuilder`], which records a node per operation) and the trainer's autodiff
//! backend (the `mrta-train` crate, which computes them). One definition of each architecture
//! ([`super::nets::forward`]) drives both, so the file a trainer exports is, node for node, the
//! network it trained; a parity test checks the numbers agree.
//!
//! Semantics are ONNX's (opset 17): numpy broadcasting for the binary operations, `MatMul`
//! broadcasting over leading axes, negative axes counted from the end, `Reshape` with 0 copying
//! the input's dimension and -1 inferring one. Every architecture keeps the batch axis first and
//! never assumes it is 1, so the trainer can run batches through the same definition.
//!
//! Parameters are created in a fixed order; each is drawn uniform in `+-bound` from the
//! backend's [`InitRng`] unless the backend was given trained values.

use crate::writer::{attr_int, Dim, GraphBuilder, InitRng};

/// The operations of the architectures. `V` is a value (a node name, or a tensor).
pub trait Ops {
    type V: Clone;
    type Error;

    /// The graph input `name` (declared with `dims`, batch first).
    fn input(&mut self, name: &str, dims: &[Dim]) -> Result<Self::V, Self::Error>;
    /// Declares `v` the graph output `name`.
    fn output(&mut self, v: &Self::V, name: &str, dims: &[Dim]) -> Result<(), Self::Error>;
    /// The next parameter, of `shape`, initialised uniform in `+-bound`.
    fn param(&mut self, shape: &[usize], bound: f32) -> Result<Self::V, Self::Error>;

    fn add(&mut self, a: &Self::V, b: &Self::V) -> Result<Self::V, Self::Error>;
    fn mul(&mut self, a: &Self::V, b: &Self::V) -> Result<Self::V, Self::Error>;
    fn div(&mut self, a: &Self::V, b: &Self::V) -> Result<Self::V, Self::Error>;
    fn matmul(&mut self, a: &Self::V, b: &Self::V) -> Result<Self::V, Self::Error>;
    fn neg(&mut self, a: &Self::V) -> Result<Self::V, Self::Error>;
    fn tanh(&mut self, a: &Self::V) -> Result<Self::V, Self::Error>;
    fn relu(&mut self, a: &Self::V) -> Result<Self::V, Self::Error>;
    /// `ln(1 + e^x)`.
    fn softplus(&mut self, a: &Self::V) -> Result<Self::V, Self::Error>;
    fn mul_scalar(&mut self, a: &Self::V, v: f32) -> Result<Self::V, Self::Error>;
    fn add_scalar(&mut self, a: &Self::V, v: f32) -> Result<Self::V, Self::Error>;
    /// Element-wise `max(a, v)`.
    fn max_scalar(&mut self, a: &Self::V, v: f32) -> Result<Self::V, Self::Error>;
    fn concat(&mut self, parts: &[&Self::V], axis: i64) -> Result<Self::V, Self::Error>;
    /// Sum over `axes`; kept as size 1 if `keep`, else removed.
    fn reduce_sum(&mut self, a: &Self::V, axes: &[i64], keep: bool)
        -> Result<Self::V, Self::Error>;
    fn unsqueeze(&mut self, a: &Self::V, axes: &[i64]) -> Result<Self::V, Self::Error>;
    fn reshape(&mut self, a: &Self::V, shape: &[i64]) -> Result<Self::V, Self::Error>;
    fn transpose(&mut self, a: &Self::V, perm: &[i64]) -> Result<Self::V, Self::Error>;
    /// `a[.., start..end, ..]` on `axis`.
    fn slice(
        &mut self,
        a: &Self::V,
        axis: i64,
        start: i64,
        end: i64,
    ) -> Result<Self::V, Self::Error>;
    fn softmax_last(&mut self, a: &Self::V) -> Result<Self::V, Self::Error>;
    fn log_softmax_last(&mut self, a: &Self::V) -> Result<Self::V, Self::Error>;

    /// `x @ W (+ b)`, W [fan_in, fan_out] and b uniform in +-1/sqrt(fan_in) (PyTorch's default
    /// for a linear layer); W is created before b.
    fn linear(
        &mut self,
        x: &Self::V,
        fan_in: usize,
        fan_out: usize,
        bias: bool,
    ) -> Result<Self::V, Self::Error> {
        let bound = 1.0 / (fan_in as f32).sqrt();
        let w = self.param(&[fan_in, fan_out], bound)?;
        let y = self.matmul(x, &w)?;
        if bias {
            let b = self.param(&[fan_out], bound)?;
            self.add(&y, &b)
        } else {
            Ok(y)
        }
    }
}

/// Where a [`GraphBuilder`]'s parameters come from.
#[derive(Debug, Default)]
pub enum Weights {
    /// Drawn from the builder's seeded generator.
    #[default]
    Random,
    /// Given, in creation order (a trained network).
    Given(std::vec::IntoIter<Vec<f32>>),
}

impl Weights {
    /// The next parameter's values: given, or drawn from `rng`.
    pub fn next(
        &mut self,
        rng: &mut InitRng,
        shape: &[usize],
        bound: f32,
    ) -> Result<Vec<f32>, String> {
        let n: usize = shape.iter().product();
        match self {
            Weights::Random => Ok((0..n).map(|_| rng.uniform(bound)).collect()),
            Weights::Given(it) => match it.next() {
                Some(v) if v.len() == n => Ok(v),
                Some(v) => Err(format!(
                    "parameter of shape {shape:?} given {} values, expected {n}",
                    v.len()
                )),
                None => Err(format!(
                    "fewer parameters given than the architecture has (ran out at one of shape \
                     {shape:?})"
                )),
            },
        }
    }

    /// After the build: every given parameter was used.
    pub fn finish(&mut self) -> Result<(), String> {
        match self {
            Weights::Given(it) if it.len() > 0 => Err(format!(
                "{} more parameters given than the architecture has",
                it.len()
            )),
            _ => Ok(()),
        }
    }
}

impl Ops for GraphBuilder {
    type V = String;
    type Error = String;

    fn input(&mut self, name: &str, dims: &[Dim]) -> Result<String, String> {
        Ok(GraphBuilder::input(self, name, dims))
    }
    fn output(&mut self, v: &String, name: &str, dims: &[Dim]) -> Result<(), String> {
        GraphBuilder::output(self, v, name, dims);
        Ok(())
    }
    fn param(&mut self, shape: &[usize], bound: f32) -> Result<String, String> {
        let data = self.weights.next(&mut self.rng, shape, bound)?;
        let stem = if shape.len() == 1 { "b" } else { "w" };
        Ok(self.tensor(stem, shape, data))
    }
    fn add(&mut self, a: &String, b: &String) -> Result<String, String> {
        Ok(GraphBuilder::add(self, a, b))
    }
    fn mul(&mut self, a: &String, b: &String) -> Result<String, String> {
        Ok(GraphBuilder::mul(self, a, b))
    }
    fn div(&mut self, a: &String, b: &String) -> Result<String, String> {
        Ok(GraphBuilder::div(self, a, b))
    }
    fn matmul(&mut self, a: &String, b: &String) -> Result<String, String> {
        Ok(GraphBuilder::matmul(self, a, b))
    }
    fn neg(&mut self, a: &String) -> Result<String, String> {
        Ok(self.unary("Neg", a))
    }
    fn tanh(&mut self, a: &String) -> Result<String, String> {
        Ok(self.unary("Tanh", a))
    }
    fn relu(&mut self, a: &String) -> Result<String, String> {
        Ok(self.unary("Relu", a))
    }
    fn softplus(&mut self, a: &String) -> Result<String, String> {
        Ok(self.unary("Softplus", a))
    }
    fn mul_scalar(&mut self, a: &String, v: f32) -> Result<String, String> {
        Ok(GraphBuilder::mul_scalar(self, a, v))
    }
    fn add_scalar(&mut self, a: &String, v: f32) -> Result<String, String> {
        Ok(GraphBuilder::add_scalar(self, a, v))
    }
    fn max_scalar(&mut self, a: &String, v: f32) -> Result<String, String> {
        let c = self.scalar(v);
        Ok(self.op("Max", &[a, &c], vec![]))
    }
    fn concat(&mut self, parts: &[&String], axis: i64) -> Result<String, String> {
        let refs: Vec<&str> = parts.iter().map(|s| s.as_str()).collect();
        Ok(GraphBuilder::concat(self, &refs, axis))
    }
    fn reduce_sum(&mut self, a: &String, axes: &[i64], keep: bool) -> Result<String, String> {
        let axes = self.ints(axes);
        Ok(self.op(
            "ReduceSum",
            &[a, &axes],
            vec![attr_int("keepdims", i64::from(keep))],
        ))
    }
    fn unsqueeze(&mut self, a: &String, axes: &[i64]) -> Result<String, String> {
        Ok(GraphBuilder::unsqueeze(self, a, axes))
    }
    fn reshape(&mut self, a: &String, shape: &[i64]) -> Result<String, String> {
        Ok(GraphBuilder::reshape(self, a, shape))
    }
    fn transpose(&mut self, a: &String, perm: &[i64]) -> Result<String, String> {
        Ok(GraphBuilder::transpose(self, a, perm))
    }
    fn slice(&mut self, a: &String, axis: i64, start: i64, end: i64) -> Result<String, String> {
        Ok(GraphBuilder::slice(self, a, axis, start, end))
    }
    fn softmax_last(&mut self, a: &String) -> Result<String, String> {
        Ok(GraphBuilder::softmax_last(self, a))
    }
    fn log_softmax_last(&mut self, a: &String) -> Result<String, String> {
        Ok(GraphBuilder::log_softmax_last(self, a))
    }
}
