//! The Q-network: a plain-Rust multilayer perceptron ([`Mlp`], used to act,
//! for the frozen target network and in model files) and its burn twin
//! ([`QNet`], trained with autodiff on the Flex CPU backend). Both hold the
//! same weights in the same layout: layer `k` maps `x` to `x W_k + b_k`,
//! `W_k` of shape `[inputs, outputs]` row-major, ReLU after every layer but
//! the last.

use super::LearnError;
use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::tensor::{Device, Tensor, TensorData};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// One dense layer.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Dense {
    pub inputs: usize,
    pub outputs: usize,
    /// `[inputs][outputs]`, row-major.
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

/// A multilayer perceptron with ReLU hidden layers and a linear output.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    layers: Vec<Dense>,
}

impl Mlp {
    /// PyTorch's default initialisation of `nn.Linear` (weights and biases
    /// uniform in ±1/√fan_in), drawn from `rng`. `sizes`: input, hidden...,
    /// output.
    pub(crate) fn init(sizes: &[usize], rng: &mut ChaCha8Rng) -> Mlp {
        let layers = sizes
            .windows(2)
            .map(|w| {
                let (inputs, outputs) = (w[0], w[1]);
                let k = 1.0 / (inputs as f32).sqrt();
                let weight = (0..inputs * outputs).map(|_| rng.random_range(-k..k)).collect();
                let bias = (0..outputs).map(|_| rng.random_range(-k..k)).collect();
                Dense {
                    inputs,
                    outputs,
                    weight,
                    bias,
                }
            })
            .collect();
        Mlp { layers }
    }

    /// Layer sizes: input, hidden..., output.
    pub fn sizes(&self) -> Vec<usize> {
        let mut s: Vec<usize> = self.layers.iter().map(|l| l.inputs).collect();
        s.extend(self.layers.last().map(|l| l.outputs));
        s
    }

    pub fn inputs(&self) -> usize {
        self.layers.first().map_or(0, |l| l.inputs)
    }

    pub fn outputs(&self) -> usize {
        self.layers.last().map_or(0, |l| l.outputs)
    }

    /// Number of parameters.
    pub fn parameters(&self) -> usize {
        self.layers.iter().map(|l| l.weight.len() + l.bias.len()).sum()
    }

    /// The network's output for one input (`x.len()` must be
    /// [`inputs`](Self::inputs); extra entries are ignored, missing ones
    /// read as 0).
    pub fn forward(&self, x: &[f32]) -> Vec<f32> {
        let mut cur: Vec<f32> = (0..self.inputs()).map(|i| x.get(i).copied().unwrap_or(0.0)).collect();
        let last = self.layers.len().saturating_sub(1);
        for (k, l) in self.layers.iter().enumerate() {
            let mut out = l.bias.clone();
            for (i, &xi) in cur.iter().enumerate() {
                let row = &l.weight[i * l.outputs..(i + 1) * l.outputs];
                for (o, &w) in out.iter_mut().zip(row) {
                    *o += xi * w;
                }
            }
            if k != last {
                for o in &mut out {
                    *o = o.max(0.0);
                }
            }
            cur = out;
        }
        cur
    }

    /// The weights as little-endian f32 bytes: per layer, `W` then `b`.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.parameters() * 4);
        for l in &self.layers {
            for v in l.weight.iter().chain(&l.bias) {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out
    }

    /// The inverse of [`to_bytes`](Self::to_bytes) for layer `sizes`.
    pub fn from_bytes(sizes: &[usize], bytes: &[u8]) -> Result<Mlp, LearnError> {
        if sizes.len() < 2 || sizes.contains(&0) {
            return Err(LearnError::Network(format!(
                "layer sizes {sizes:?}: need at least an input and an output, none zero"
            )));
        }
        let want: usize = sizes
            .windows(2)
            .map(|w| w[0].saturating_mul(w[1]).saturating_add(w[1]))
            .sum();
        if bytes.len() != want.saturating_mul(4) {
            return Err(LearnError::Network(format!(
                "layer sizes {sizes:?} need {want} weights ({} bytes), got {} bytes",
                want * 4,
                bytes.len()
            )));
        }
        let mut vals = bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]));
        let mut layers = Vec::new();
        for w in sizes.windows(2) {
            let (inputs, outputs) = (w[0], w[1]);
            let weight: Vec<f32> = vals.by_ref().take(inputs * outputs).collect();
            let bias: Vec<f32> = vals.by_ref().take(outputs).collect();
            if weight.iter().chain(&bias).any(|v| !v.is_finite()) {
                return Err(LearnError::Network("a weight is not finite".into()));
            }
            layers.push(Dense {
                inputs,
                outputs,
                weight,
                bias,
            });
        }
        Ok(Mlp { layers })
    }

    /// The soft target update `self ← τ · other + (1 − τ) · self` (DDPG's
    /// target networks); `other` must have the same sizes.
    pub(crate) fn blend(&mut self, other: &Mlp, tau: f32) -> Result<(), LearnError> {
        if self.sizes() != other.sizes() {
            return Err(LearnError::Network(format!(
                "blending networks of sizes {:?} and {:?}",
                self.sizes(),
                other.sizes()
            )));
        }
        for (a, b) in self.layers.iter_mut().zip(&other.layers) {
            for (x, y) in a
                .weight
                .iter_mut()
                .chain(a.bias.iter_mut())
                .zip(b.weight.iter().chain(&b.bias))
            {
                *x = tau * y + (1.0 - tau) * *x;
            }
        }
        Ok(())
    }

    /// The burn twin of this network on `device`.
    pub(crate) fn to_burn(&self, device: &Device) -> QNet {
        let layers = self
            .layers
            .iter()
            .map(|l| Linear {
                weight: Param::from_tensor(Tensor::from_data(
                    TensorData::new(l.weight.clone(), [l.inputs, l.outputs]),
                    device,
                )),
                bias: Some(Param::from_tensor(Tensor::from_data(
                    TensorData::new(l.bias.clone(), [l.outputs]),
                    device,
                ))),
            })
            .collect();
        QNet { layers }
    }

    /// The weights of a burn network.
    pub(crate) fn from_burn(net: &QNet) -> Result<Mlp, LearnError> {
        let read = |t: Tensor<2>| -> Result<Vec<f32>, LearnError> { to_vec(t.into_data()) };
        let mut layers = Vec::with_capacity(net.layers.len());
        for l in &net.layers {
            let w = l.weight.val();
            let [inputs, outputs] = w.dims();
            let weight = read(w)?;
            let bias = match &l.bias {
                Some(b) => to_vec(b.val().into_data())?,
                None => vec![0.0; outputs],
            };
            layers.push(Dense {
                inputs,
                outputs,
                weight,
                bias,
            });
        }
        Ok(Mlp { layers })
    }
}

pub(crate) fn to_vec(d: TensorData) -> Result<Vec<f32>, LearnError> {
    d.as_slice::<f32>()
        .map(|s| s.to_vec())
        .map_err(|e| LearnError::Network(format!("reading a tensor: {e:?}")))
}

/// The burn network: linear layers, ReLU between them.
#[derive(Module, Debug)]
pub(crate) struct QNet {
    pub layers: Vec<Linear>,
}

impl QNet {
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let last = self.layers.len().saturating_sub(1);
        let mut x = x;
        for (k, l) in self.layers.iter().enumerate() {
            x = l.forward(x);
            if k != last {
                x = burn::tensor::activation::relu(x);
            }
        }
        x
    }
}

/// Index of the largest value (the first of equal ones; 0 if empty).
/// The index of the largest of `v` whose `mask` flag is set (the first of
/// equals); `None` if none is set. A mask shorter than `v` masks the rest.
pub(crate) fn masked_argmax(v: &[f32], mask: &[bool]) -> Option<usize> {
    let mut best: Option<usize> = None;
    for (i, &x) in v.iter().enumerate() {
        if mask.get(i).copied().unwrap_or(false) && best.is_none_or(|b| x > v[b]) {
            best = Some(i);
        }
    }
    best
}

pub(crate) fn argmax(v: &[f32]) -> usize {
    let mut best = 0;
    for (i, &x) in v.iter().enumerate() {
        if x > v[best] {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn bytes_round_trip_and_sizes() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let m = Mlp::init(&[3, 10, 10, 6], &mut rng);
        assert_eq!(m.parameters(), 40 + 110 + 66, "Table 2's parameter counts");
        let back = Mlp::from_bytes(&m.sizes(), &m.to_bytes()).unwrap();
        assert_eq!(back, m);
        assert!(Mlp::from_bytes(&[3, 10, 6], &m.to_bytes()).is_err());
    }

    #[test]
    fn burn_forward_matches_plain_forward() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let m = Mlp::init(&[3, 10, 10, 6], &mut rng);
        let device = Device::flex();
        let net = m.to_burn(&device);
        let xs: Vec<[f32; 3]> = (0..8)
            .map(|i| [i as f32 * 0.3 - 1.0, 0.5 - i as f32 * 0.1, (i as f32).sin()])
            .collect();
        let flat: Vec<f32> = xs.iter().flatten().copied().collect();
        let out = net.forward(Tensor::from_data(TensorData::new(flat, [8, 3]), &device));
        let out = to_vec(out.into_data()).unwrap();
        for (i, x) in xs.iter().enumerate() {
            let plain = m.forward(x);
            for (a, b) in plain.iter().zip(&out[i * 6..(i + 1) * 6]) {
                assert!((a - b).abs() <= 1e-5 * (1.0 + a.abs()), "{a} vs {b}");
            }
        }
        assert_eq!(Mlp::from_burn(&net).unwrap(), m);
    }
}
