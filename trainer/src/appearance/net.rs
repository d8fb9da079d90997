//! The embedding network (tch): one CNN, the same weights for both branches of the Siamese pair.
//!
//! Input: crops as the edge cuts them, `u8 [batch, H, W, 3]` BGR HWC. Inside the network:
//! cast to float → NCHW → `(x / 255 − 0.5) / 0.25` (exactly the order of operations the exported
//! ONNX graph uses, so the two agree bit for bit up to the convolutions) → stages → global
//! average pool → linear → L2 normalisation. See the module docs of [`crate::appearance`] for the
//! architecture and its cost.

use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

/// Sizes of the embedding network.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct EmbedConfig {
    /// Output channels of each stage; every stage halves the height and the width.
    pub widths: Vec<i64>,
    /// Stride-1 3×3 convolutions after each stage's stride-2 one.
    pub extra_convs: usize,
    /// Length of the embedding, `D`.
    pub embedding_dim: i64,
}

impl Default for EmbedConfig {
    fn default() -> Self {
        Self { widths: vec![16, 32, 64, 128], extra_convs: 1, embedding_dim: 128 }
    }
}

impl EmbedConfig {
    /// The factor by which the input height and width must be divisible.
    pub fn stride(&self) -> i64 {
        1 << self.widths.len()
    }

    /// Multiply-accumulates of one forward pass over one `height × width` crop (convolutions and
    /// the linear layer; the element-wise operations are a rounding error beside them).
    pub fn macs(&self, height: i64, width: i64) -> u64 {
        let (mut h, mut w, mut cin) = (height, width, 3i64);
        let mut total = 0u64;
        for &c in &self.widths {
            h = (h + 1) / 2;
            w = (w + 1) / 2;
            let positions = (h * w) as u64;
            total += positions * 9 * (cin * c) as u64;
            total += self.extra_convs as u64 * positions * 9 * (c * c) as u64;
            cin = c;
        }
        total + (cin * self.embedding_dim) as u64
    }

    /// Parameters (weights and biases).
    pub fn parameters(&self) -> u64 {
        let mut cin = 3i64;
        let mut total = 0i64;
        for &c in &self.widths {
            total += 9 * cin * c + c;
            total += self.extra_convs as i64 * (9 * c * c + c);
            cin = c;
        }
        (total + cin * self.embedding_dim + self.embedding_dim) as u64
    }
}

/// Name of stage `s`'s convolution `k` in the variable store (`k = 0` is the stride-2 one).
pub fn conv_name(stage: usize, k: usize) -> String {
    format!("s{stage}c{k}")
}

/// Name of the final linear layer in the variable store.
pub const FC: &str = "fc";

/// The embedding network and its weights.
#[derive(Debug)]
pub struct EmbedNet {
    /// The weights (`s{stage}c{k}.weight|bias`, `fc.weight|bias`).
    pub vs: nn::VarStore,
    /// Its sizes.
    pub config: EmbedConfig,
    convs: Vec<Vec<nn::Conv2D>>,
    fc: nn::Linear,
}

impl EmbedNet {
    /// A network with fresh weights drawn from libtorch's generator seeded with `seed` (under the
    /// trainer's process-wide initialisation lock, so runs in one process never interleave).
    pub fn new(config: &EmbedConfig, seed: u64) -> Self {
        crate::learn::net::seeded(seed, || Self::build(config, Device::Cpu))
    }

    fn build(config: &EmbedConfig, device: Device) -> Self {
        let vs = nn::VarStore::new(device);
        let root = vs.root();
        let mut convs = Vec::new();
        let mut cin = 3i64;
        for (s, &c) in config.widths.iter().enumerate() {
            let mut stage = Vec::new();
            let down = nn::ConvConfig { stride: 2, padding: 1, ..Default::default() };
            stage.push(nn::conv2d(&root / conv_name(s, 0), cin, c, 3, down));
            for k in 0..config.extra_convs {
                let same = nn::ConvConfig { stride: 1, padding: 1, ..Default::default() };
                stage.push(nn::conv2d(&root / conv_name(s, k + 1), c, c, 3, same));
            }
            convs.push(stage);
            cin = c;
        }
        let fc = nn::linear(&root / FC, cin, config.embedding_dim, Default::default());
        Self { vs, config: config.clone(), convs, fc }
    }

    /// Embeddings `[batch, D]`, unit length, of crops given as a `u8 [batch, H, W, 3]` tensor.
    pub fn forward(&self, crops: &Tensor) -> Tensor {
        let x = normalise_input(crops);
        let mut h = x;
        for stage in &self.convs {
            for conv in stage {
                h = conv.forward(&h).relu();
            }
        }
        let pooled = h.mean_dim([2i64, 3].as_slice(), false, Kind::Float);
        l2_normalise(&self.fc.forward(&pooled))
    }

    /// Embeddings of `n` crops of `height × width` held as HWC bytes, without gradients, in
    /// chunks of `chunk` crops; row-major `[n, D]`.
    pub fn embed_bytes(&self, bytes: &[u8], height: usize, width: usize, chunk: usize) -> Vec<f32> {
        let per = height * width * 3;
        let mut out = Vec::with_capacity(bytes.len() / per.max(1) * self.config.embedding_dim as usize);
        tch::no_grad(|| {
            for part in bytes.chunks(per * chunk.max(1)) {
                let n = (part.len() / per) as i64;
                let t = Tensor::from_slice(part).view([n, height as i64, width as i64, 3]);
                out.extend(super::net::values_f32(&self.forward(&t)));
            }
        });
        out
    }

    /// Copy every weight of `other` (same configuration) into this network.
    pub fn copy_from(&mut self, other: &EmbedNet) -> anyhow::Result<()> {
        self.vs.copy(&other.vs).map_err(|e| anyhow::anyhow!("copying weights: {e}"))
    }
}

/// The contract's input normalisation: `u8 [N, H, W, 3]` → float `[N, 3, H, W]`,
/// `(x / 255 − 0.5) / 0.25`.
pub fn normalise_input(crops: &Tensor) -> Tensor {
    let x = crops.to_kind(Kind::Float).permute([0, 3, 1, 2]);
    ((x / 255.0) - 0.5) / 0.25
}

/// Rows divided by their L2 norm (a zero row stays zero).
pub fn l2_normalise(x: &Tensor) -> Tensor {
    let norm = x.square().sum_dim_intlist([1i64].as_slice(), true, Kind::Float).sqrt().clamp_min(1e-12);
    x / norm
}

/// The values of a tensor as f32, row-major.
pub fn values_f32(t: &Tensor) -> Vec<f32> {
    Vec::<f32>::try_from(&t.to_device(Device::Cpu).to_kind(Kind::Float).contiguous().flatten(0, -1)).unwrap_or_default()
}
