//! The encoder's layers after the convolutions, named by their role, so that a report can
//! time each alone on the model's own shapes and weights (`sutureformer bench --layers`;
//! [`Model::conv_layer`] is the same for the convolutions).

use super::Model;
use super::arch::slot;
use crate::nn::{Linear, Tensor};
use crate::{Error, Result};

/// A linear layer of the encoder after the CNN.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EncoderLinear {
    /// `cnn_proj`: the pooled last channels to the feature (`C → F`), once a frame.
    CnnProj,
    /// The observed coordinate's encoder, first layer (`4Q → H`, then ReLU), once a token.
    CoordHidden,
    /// Its second layer (`H → Oc`).
    CoordOut,
    /// `obs_proj`: `[feature | coordinate encoding] → D`, once a token.
    ObsProj,
    /// Transformer layer `l`'s query, key and value projection (`D → 3D`).
    InProj(usize),
    /// Layer `l`'s attention output projection (`D → D`).
    OutProj(usize),
    /// Layer `l`'s first feed-forward layer (`D → d_ff`, then GELU).
    FeedForward(usize),
    /// Layer `l`'s second feed-forward layer (`d_ff → D`).
    FeedForwardOut(usize),
}

/// A LayerNorm of the encoder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EncoderNorm {
    /// Layer `l`'s norm after the attention's residual add.
    Attention(usize),
    /// Layer `l`'s norm after the feed-forward residual add.
    FeedForward(usize),
    /// The final norm of `z_ctx`.
    Final,
}

const NO_LAYER: Error = Error::Unsupported {
    what: "Transformer layer index past the encoder",
};

impl<'a> Model<'a> {
    /// The encoder's linear layer `which`, as the encoder runs it.
    pub fn encoder_linear(&self, which: EncoderLinear) -> Result<Linear<'a>> {
        let a = &self.arch;
        let (d, after) = (a.d_model, a.after_convs());
        let layer = |l: usize, s: usize| {
            if l < a.n_layers {
                Ok(a.layer_slot(l) + s)
            } else {
                Err(NO_LAYER)
            }
        };
        let last = a.cnn_channels.as_slice()[a.n_convs()];
        let (slot, n_in, n_out) = match which {
            EncoderLinear::CnnProj => (after + slot::PROJ, last, a.cnn_feat),
            EncoderLinear::CoordHidden => (after + slot::COORD_OBS, a.coord_in(), a.coord_hidden),
            EncoderLinear::CoordOut => (after + slot::COORD_OBS + 2, a.coord_hidden, a.coord_out),
            EncoderLinear::ObsProj => (after + slot::OBS_PROJ, a.cnn_feat + a.coord_out, d),
            EncoderLinear::InProj(l) => (layer(l, slot::IN_PROJ)?, d, 3 * d),
            EncoderLinear::OutProj(l) => (layer(l, slot::OUT_PROJ)?, d, d),
            EncoderLinear::FeedForward(l) => (layer(l, slot::FF0)?, d, a.d_ff),
            EncoderLinear::FeedForwardOut(l) => (layer(l, slot::FF1)?, a.d_ff, d),
        };
        self.linear(slot, n_in, n_out)
    }

    /// The weight and bias of the encoder's LayerNorm `which` (for [`crate::nn::layer_norm`]).
    pub fn encoder_norm(&self, which: EncoderNorm) -> Result<(Tensor<'a>, Tensor<'a>)> {
        let a = &self.arch;
        let slot = match which {
            EncoderNorm::Attention(l) if l < a.n_layers => a.layer_slot(l) + slot::NORM1,
            EncoderNorm::FeedForward(l) if l < a.n_layers => a.layer_slot(l) + slot::NORM2,
            EncoderNorm::Final => a.after_layers() + slot::FINAL_NORM,
            _ => return Err(NO_LAYER),
        };
        Ok((self.tensors[slot], self.tensors[slot + 1]))
    }
}
