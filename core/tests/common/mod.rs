//! Test and bench helper: seeded random `weights.safetensors` bytes for any architecture,
//! written by the `safetensors` crate (the format's reference implementation), and a
//! reader of every tensor by name.

#![allow(dead_code)]

use std::collections::HashMap;

use safetensors::tensor::{Dtype, SafeTensors, TensorView, serialize};
use sutureformer_core::model::Architecture;

/// The `architecture` metadata object of `a` (sizes only plus the fixed choices).
pub fn arch_json(a: &Architecture) -> String {
    let list = |v: &[usize]| {
        let items: Vec<String> = v.iter().map(|x| x.to_string()).collect();
        format!("[{}]", items.join(","))
    };
    format!(
        concat!(
            "{{\"activation_cnn\":\"relu\",\"activation_ff\":\"gelu_erf\",",
            "\"attention_mask\":\"causal+padding\",\"cnn_channels\":{},\"cnn_feat\":{},",
            "\"cnn_strides\":{},\"conv_kernel\":3,\"conv_padding\":1,\"coord_freqs\":{},",
            "\"coord_hidden\":{},\"coord_in\":{},\"coord_out\":{},\"d_ff\":{},\"d_head\":{},",
            "\"d_model\":{},\"d_state\":{},\"dir_hidden\":{},\"mag_hidden\":{},\"max_len\":{},",
            "\"n_actions\":9,\"n_heads\":{},\"n_layers\":{},\"norm_eps\":1e-05,\"step_dim\":{},",
            "\"transformer_norm\":\"post\"}}"
        ),
        list(a.cnn_channels.as_slice()),
        a.cnn_feat,
        list(a.cnn_strides.as_slice()),
        a.coord_freqs,
        a.coord_hidden,
        a.coord_in(),
        a.coord_out,
        a.d_ff,
        a.d_head(),
        a.d_model,
        a.d_state(),
        list(a.dir_hidden.as_slice()),
        list(a.mag_hidden.as_slice()),
        a.max_len,
        a.n_heads,
        a.n_layers,
        a.step_dim,
    )
}

/// A small xorshift generator.
pub struct Rng(pub u64);

impl Rng {
    /// Uniform in `[-1, 1)`.
    pub fn uniform(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
}

/// Random weights for `a`: weights uniform in `±1/√fan_in`, biases in `±0.1`, norm
/// scales in `1 ± 0.1`, the position table in `±0.5`. With `meta`, the header carries
/// the `__metadata__` of a bundle.
pub fn random_weights(a: &Architecture, seed: u64, meta: bool) -> Vec<u8> {
    random_weights_with(a, seed, meta.then_some(&[][..]))
}

/// [`random_weights`] with the bundle's `__metadata__` plus the `extra` keys (e.g.
/// `guidance_mode`, `obs_stride`) when `meta` is given, none when it is `None`. Written by
/// the `safetensors` crate, so core's reader is checked against the format's own
/// implementation.
pub fn random_weights_with(a: &Architecture, seed: u64, meta: Option<&[(&str, &str)]>) -> Vec<u8> {
    let mut rng = Rng(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1);
    let specs: Vec<_> = (0..a.tensor_count())
        .map(|k| a.tensor(k).unwrap())
        .collect();
    let mut tensors = Vec::new();
    for s in &specs {
        let name = s.name.as_str().to_string();
        let dims = s.shape.as_slice().to_vec();
        let fan_in: usize = dims[1..].iter().product();
        let mut data = Vec::new();
        for _ in 0..s.shape.numel() {
            let u = rng.uniform();
            let v = if name == "pos_table" {
                0.5 * u
            } else if name.contains("norm") && name.ends_with("weight") {
                1.0 + 0.1 * u
            } else if name.ends_with("bias") {
                0.1 * u
            } else {
                u / (fan_in.max(1) as f32).sqrt()
            };
            data.extend_from_slice(&v.to_le_bytes());
        }
        tensors.push((name, dims, data));
    }
    let views = tensors.iter().map(|(name, dims, data)| {
        let view = TensorView::new(Dtype::F32, dims.clone(), data).unwrap();
        (name.clone(), view)
    });
    let info = meta.map(|extra| {
        let mut m = HashMap::from([
            ("architecture".to_string(), arch_json(a)),
            ("format".to_string(), "sutureformer".to_string()),
            ("format_version".to_string(), "1".to_string()),
        ]);
        m.extend(extra.iter().map(|(k, v)| (k.to_string(), v.to_string())));
        m
    });
    serialize(views, info).unwrap()
}

/// Every tensor of a weights file by name, as `f32`s (read with the `safetensors` crate).
pub fn tensors(bytes: &[u8]) -> HashMap<String, Vec<f32>> {
    let st = SafeTensors::deserialize(bytes).unwrap();
    st.tensors()
        .into_iter()
        .map(|(name, view)| {
            let v = view
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            (name, v)
        })
        .collect()
}

/// A small architecture for fast tests (crop 16 or so).
pub fn tiny() -> Architecture {
    use sutureformer_core::model::Dims;
    Architecture {
        cnn_channels: Dims::new(&[4, 8, 8, 12]).unwrap(),
        cnn_strides: Dims::new(&[1, 2, 2]).unwrap(),
        cnn_feat: 12,
        coord_freqs: 16,
        coord_hidden: 10,
        coord_out: 6,
        d_model: 12,
        n_heads: 3,
        d_ff: 20,
        n_layers: 2,
        max_len: 24,
        step_dim: 5,
        step_inputs: 1,
        dir_hidden: Dims::new(&[14, 7, 5]).unwrap(),
        mag_hidden: Dims::new(&[6]).unwrap(),
    }
}
