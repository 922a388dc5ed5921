//! The convolutional image encoder.
//!
//! ```text
//! image [B, 2, 64, 64]
//!   -> conv 2->16 k5 s2 p2, ReLU  [B, 16, 32, 32]
//!   -> conv 16->32 k3 s2 p1, ReLU [B, 32, 16, 16]
//!   -> conv 32->32 k3 s2 p1, ReLU [B, 32, 8, 8]
//!   -> tokens: the 64 positions, 32-d each        [B, 64, 32]  (keys/values for cross-attention)
//!   -> flatten (channel-major, as torch) [B, 2048] -> Linear -> ReLU: f_img [B, 256]
//! ```
//!
//! Channel counts and the image size are configurable so the gradient checks can run a small
//! copy of the same code; kernels, strides and paddings are the spec's.

use serde::{Deserialize, Serialize};

use crate::autodiff::{Real, Tape, Var};

use super::error::{in_range, NnError, Result};
use super::init::{tensor, Init, GAIN_HIDDEN};
use super::linear::Linear;
use super::model::MAX_WIDTH;
use super::params::{Bound, ParamId, ParamStore};

/// A 2-D convolution layer (square kernel, same stride and padding on both axes).
#[derive(Debug, Clone)]
pub struct Conv2d {
    /// Weight `[c_out, c_in, k, k]`.
    pub w: ParamId,
    /// Bias `[c_out]`.
    pub b: ParamId,
    /// Input channels.
    pub c_in: usize,
    /// Output channels.
    pub c_out: usize,
    /// Kernel size.
    pub k: usize,
    /// Stride.
    pub stride: usize,
    /// Zero padding.
    pub pad: usize,
}

/// The geometry of a [`Conv2d`] and the gain of its orthogonal initialisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conv2dConfig {
    /// Input channels.
    pub c_in: usize,
    /// Output channels.
    pub c_out: usize,
    /// Kernel size.
    pub k: usize,
    /// Stride.
    pub stride: usize,
    /// Zero padding.
    pub pad: usize,
    /// Gain of the weight's orthogonal initialisation.
    pub gain: f64,
}

impl Conv2d {
    /// Registers `{name}.w` (orthogonal on the `[c_out, c_in k k]` matrix, with `gain`) and
    /// `{name}.b` (zeros).
    pub fn new<T: Real>(store: &mut ParamStore<T>, init: &mut Init, name: &str, config: Conv2dConfig) -> Result<Self> {
        let Conv2dConfig { c_in, c_out, k, stride, pad, gain } = config;
        let w = init.orthogonal(c_out, c_in * k * k, gain);
        let w = store.add(format!("{name}.w"), tensor(&[c_out, c_in, k, k], &w))?;
        let b = store.add(format!("{name}.b"), tensor(&[c_out], &vec![0.0; c_out]))?;
        Ok(Conv2d { w, b, c_in, c_out, k, stride, pad })
    }

    /// Output side length for an input side length.
    pub fn out_size(&self, size: usize) -> usize {
        conv_out(size, self.k, self.stride, self.pad)
    }

    /// Convolves `x` (`[B, c_in, H, W]`).
    pub fn forward<T: Real>(&self, tape: &mut Tape<T>, p: &Bound, x: Var) -> Result<Var> {
        Ok(tape.conv2d(x, p.var(self.w), Some(p.var(self.b)), self.stride, self.pad)?)
    }
}

/// Kernel, stride and padding of the three convolutions (the spec's; not configurable).
const LAYERS: [(usize, usize, usize); 3] = [(5, 2, 2), (3, 2, 1), (3, 2, 1)];

/// Output side length of a convolution with kernel `k`, `stride` and `pad` on a side of `size`.
fn conv_out(size: usize, k: usize, stride: usize, pad: usize) -> usize {
    (size + 2 * pad).saturating_sub(k) / stride + 1
}

/// Most output channels of one convolution (the spec uses 16 and 32): with [`MAX_FEATURE_MAP`]
/// it keeps one image's feature maps small enough for a minibatch on a 24 GiB machine.
pub const MAX_CHANNELS: usize = 256;

/// Largest image side the encoder accepts, cells (the simulator renders at most as many).
pub const MAX_IMAGE_SIZE: usize = 1024;

/// Most numbers in one image's three feature maps together (2^22, 16 MiB in f32; the spec's
/// encoder has 26 624): a tape keeps a few copies of them for each image of a minibatch.
pub const MAX_FEATURE_MAP: usize = 1 << 22;

/// Most weights of the projection from the flattened last map to f_img (2^26, 256 MiB in f32;
/// the spec's has 524 288): its gradient and Adam's two moments are as large again.
pub const MAX_PROJECTION: usize = 1 << 26;

/// Sizes of the image encoder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CnnConfig {
    /// Image channels (2).
    pub in_channels: usize,
    /// Image side length (64).
    pub image_size: usize,
    /// Output channels of the three convolutions (16, 32, 32).
    pub channels: [usize; 3],
    /// Width of f_img (256).
    pub out_dim: usize,
}

impl CnnConfig {
    /// The spec's encoder.
    pub const SPEC: CnnConfig = CnnConfig { in_channels: 2, image_size: 64, channels: [16, 32, 32], out_dim: 256 };

    /// Side lengths of the three feature maps.
    pub fn map_sizes(&self) -> [usize; 3] {
        let mut size = self.image_size;
        LAYERS.map(|(k, stride, pad)| {
            size = conv_out(size, k, stride, pad);
            size
        })
    }

    /// Checks every size before anything is allocated, naming the field as in a training config
    /// (`model.cnn.image_size`): `in_channels` and each of `channels` lie in `1..=`[`MAX_CHANNELS`]
    /// (the trainer checks that `in_channels` is the simulator's 2), `image_size` in
    /// `1..=`[`MAX_IMAGE_SIZE`],
    /// `out_dim` in `1..=`[`MAX_WIDTH`]; the feature maps of one image may
    /// hold at most [`MAX_FEATURE_MAP`] numbers and the projection at most [`MAX_PROJECTION`] weights.
    pub fn validate(&self) -> Result<()> {
        in_range("model.cnn.in_channels", self.in_channels, MAX_CHANNELS)?;
        in_range("model.cnn.image_size", self.image_size, MAX_IMAGE_SIZE)?;
        for (i, &c) in self.channels.iter().enumerate() {
            in_range(&format!("model.cnn.channels[{i}]"), c, MAX_CHANNELS)?;
        }
        in_range("model.cnn.out_dim", self.out_dim, MAX_WIDTH)?;
        let maps = self.map_sizes();
        // Saturating: the bounds above keep these small, but the check must not be what overflows.
        let numbers = (0..3).fold(0usize, |acc, i| {
            acc.saturating_add(self.channels[i].saturating_mul(maps[i]).saturating_mul(maps[i]))
        });
        if numbers > MAX_FEATURE_MAP {
            return Err(NnError::config(
                "model.cnn.image_size",
                format!(
                    "with channels {:?} one image's feature maps hold {numbers} numbers, more than {MAX_FEATURE_MAP}; \
                     use a smaller image or fewer channels",
                    self.channels
                ),
            ));
        }
        let projection = (self.channels[2] * maps[2] * maps[2]).saturating_mul(self.out_dim);
        if projection > MAX_PROJECTION {
            return Err(NnError::config(
                "model.cnn.out_dim",
                format!(
                    "the projection of the last feature map to out_dim = {} has {projection} weights, more than \
                     {MAX_PROJECTION}; use a smaller out_dim, image or channels[2]",
                    self.out_dim
                ),
            ));
        }
        Ok(())
    }
}

/// The CNN encoder's outputs.
#[derive(Debug, Clone, Copy)]
pub struct CnnOutput {
    /// `f_img`, `[B, out_dim]`.
    pub feature: Var,
    /// Image tokens `[B, positions, channels[2]]`.
    pub tokens: Var,
}

/// Three convolutions, then a linear projection of the flattened map (module docs).
///
/// A 12 x 12 image shrinks to a 2 x 2 last map (12 -> 6 -> 3 -> 2), so there are 4 tokens; both
/// outputs come after a ReLU and are never negative:
///
/// ```
/// use mmdegat::autodiff::{Tape, Tensor};
/// use mmdegat::nn::conv::{CnnConfig, CnnEncoder};
/// use mmdegat::nn::{init::Init, ParamStore};
///
/// let config = CnnConfig { in_channels: 2, image_size: 12, channels: [2, 3, 2], out_dim: 5 };
/// let mut store = ParamStore::<f64>::new();
/// let cnn = CnnEncoder::new(&mut store, &mut Init::new(0), "cnn", config).unwrap();
/// assert_eq!((cnn.map_size, cnn.num_tokens()), (2, 4));
/// let mut tape = Tape::inference();
/// let p = store.bind(&mut tape);
/// let pixels: Vec<f64> = (0..2 * 12 * 12).map(|i| (i % 7) as f64 / 7.0).collect();
/// let img = tape.constant(Tensor::from_shape_vec(vec![1, 2, 12, 12], pixels).unwrap());
/// let out = cnn.forward(&mut tape, &p, img).unwrap();
/// assert_eq!(tape.shape(out.feature), &[1, 5]); // f_img [B, out_dim]
/// assert_eq!(tape.shape(out.tokens), &[1, 4, 2]); // [B, positions, channels[2]]
/// assert!(tape.value(out.feature).iter().chain(tape.value(out.tokens)).all(|&v| v >= 0.0));
/// assert!(tape.value(out.feature).iter().any(|&v| v > 0.0));
/// ```
#[derive(Debug, Clone)]
pub struct CnnEncoder {
    /// The convolutions.
    pub convs: [Conv2d; 3],
    /// Flattened map -> f_img.
    pub fc: Linear,
    /// The sizes.
    pub config: CnnConfig,
    /// Side length of the last feature map.
    pub map_size: usize,
}

impl CnnEncoder {
    /// Registers `{name}.c1`, `.c2`, `.c3`, `.fc` (all with the hidden gain sqrt 2), after
    /// [`CnnConfig::validate`].
    pub fn new<T: Real>(store: &mut ParamStore<T>, init: &mut Init, name: &str, config: CnnConfig) -> Result<Self> {
        config.validate()?;
        let [a, b, c] = config.channels;
        let mut conv = |i: usize, c_in: usize, c_out: usize| {
            let (k, stride, pad) = LAYERS[i];
            let config = Conv2dConfig { c_in, c_out, k, stride, pad, gain: GAIN_HIDDEN };
            Conv2d::new(store, init, &format!("{name}.c{}", i + 1), config)
        };
        let c1 = conv(0, config.in_channels, a)?;
        let c2 = conv(1, a, b)?;
        let c3 = conv(2, b, c)?;
        let map_size = c3.out_size(c2.out_size(c1.out_size(config.image_size)));
        let flat = c * map_size * map_size;
        let fc = Linear::new(store, init, &format!("{name}.fc"), flat, config.out_dim, GAIN_HIDDEN, true)?;
        Ok(CnnEncoder { convs: [c1, c2, c3], fc, config, map_size })
    }

    /// Number of image tokens (positions of the last feature map).
    pub fn num_tokens(&self) -> usize {
        self.map_size * self.map_size
    }

    /// Encodes images `[B, in_channels, image_size, image_size]`.
    pub fn forward<T: Real>(&self, tape: &mut Tape<T>, p: &Bound, images: Var) -> Result<CnnOutput> {
        let s = tape.shape(images).to_vec();
        let want = [self.config.in_channels, self.config.image_size, self.config.image_size];
        if s.len() != 4 || s[1..] != want {
            return Err(NnError::Batch(format!("images {s:?}, the encoder expects [B, {want:?}]")));
        }
        let mut x = images;
        for conv in &self.convs {
            let y = conv.forward(tape, p, x)?;
            x = tape.relu(y);
        }
        let (b, c, t) = (s[0], self.config.channels[2], self.num_tokens());
        let flat = tape.reshape(x, &[b, c * t])?;
        let f = self.fc.forward(tape, p, flat)?;
        let feature = tape.relu(f);
        let maps = tape.reshape(x, &[b, c, t])?;
        let tokens = tape.transpose(maps, 1, 2)?;
        Ok(CnnOutput { feature, tokens })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::checks::Gen;
    use crate::nn::testing::gradcheck;

    const SMALL: CnnConfig = CnnConfig { in_channels: 2, image_size: 12, channels: [2, 3, 2], out_dim: 5 };

    #[test]
    fn spec_shapes_and_tokens_are_the_last_map_positions() {
        let mut store = ParamStore::<f32>::new();
        let cnn = CnnEncoder::new(&mut store, &mut Init::new(0), "cnn", CnnConfig::SPEC).unwrap();
        assert_eq!((cnn.map_size, cnn.fc.d_in), (8, 2048));
        let mut tape = Tape::inference();
        let p = store.bind(&mut tape);
        let img = tape.constant(Gen::new(1).uniform(&[2, 2, 64, 64], 0.0, 1.0).mapv(|v| v as f32));
        let out = cnn.forward(&mut tape, &p, img).unwrap();
        assert_eq!(tape.shape(out.feature), [2, 256]);
        assert_eq!(tape.shape(out.tokens), [2, 64, 32]);
        let bad = tape.constant(crate::autodiff::Tensor::zeros(vec![2, 1, 64, 64]));
        assert!(cnn.forward(&mut tape, &p, bad).is_err());
    }

    #[test]
    fn token_t_is_channel_vector_at_position_t() {
        let mut store = ParamStore::<f64>::new();
        let cnn = CnnEncoder::new(&mut store, &mut Init::new(0), "cnn", SMALL).unwrap();
        let mut tape = Tape::inference();
        let p = store.bind(&mut tape);
        let img = tape.constant(Gen::new(2).uniform(&[2, 2, 12, 12], 0.0, 1.0));
        let out = cnn.forward(&mut tape, &p, img).unwrap();
        // Recompute the last map directly and compare position by position.
        let mut x = img;
        for conv in &cnn.convs {
            let y = conv.forward(&mut tape, &p, x).unwrap();
            x = tape.relu(y);
        }
        let (map, tok) = (tape.value(x).clone(), tape.value(out.tokens).clone());
        for b in 0..2 {
            for c in 0..2 {
                for t in 0..4 {
                    assert_eq!(tok[[b, t, c]], map[[b, c, t / 2, t % 2]]);
                }
            }
        }
    }

    #[test]
    fn cnn_gradient_wrt_image_and_parameters() {
        let mut store = ParamStore::<f64>::new();
        let cnn = CnnEncoder::new(&mut store, &mut Init::new(5), "cnn", SMALL).unwrap();
        let mut g = Gen::new(6);
        let n = store.len();
        let mut inputs: Vec<_> = store.values().to_vec();
        // Non-zero biases: ReLU units are then not all at the same side of their kink.
        for (i, (name, v)) in store.iter().enumerate() {
            if name.ends_with(".b") {
                inputs[i] = g.uniform(v.shape(), -0.2, 0.2);
            }
        }
        inputs.push(g.uniform(&[2, 2, 12, 12], 0.0, 1.0));
        let report = gradcheck(&inputs, |t, v| {
            let out = cnn.forward(t, &Bound::from_vars(v[..n].to_vec()), v[n])?;
            let tok = t.reshape(out.tokens, &[2, 8])?;
            Ok(t.concat(&[out.feature, tok], 1)?)
        });
        assert!(report.passed(), "{report}");
    }
}
