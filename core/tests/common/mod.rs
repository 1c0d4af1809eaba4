//! Test and bench helper: seeded random `weights.safetensors` bytes for any architecture,
//! written the way `models/train/sutureformer_train/st.py` writes them (compact header,
//! `__metadata__` first, tensors sorted by name, header padded with spaces to a multiple
//! of 8, data in header order).

#![allow(dead_code)]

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
    let mut rng = Rng(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1);
    let mut specs: Vec<_> = (0..a.tensor_count())
        .map(|k| a.tensor(k).unwrap())
        .collect();
    specs.sort_by(|x, y| x.name.as_str().cmp(y.name.as_str()));
    let mut header = String::from("{");
    if meta {
        let arch = arch_json(a).replace('"', "\\\"");
        header.push_str(&format!(
            "\"__metadata__\":{{\"architecture\":\"{arch}\",\"format\":\"sutureformer\",\"format_version\":\"1\"}},"
        ));
    }
    let mut data = Vec::new();
    for (i, s) in specs.iter().enumerate() {
        let name = s.name.as_str();
        let dims = s.shape.as_slice();
        let n = s.shape.numel();
        let fan_in: usize = dims[1..].iter().product();
        let begin = data.len();
        for _ in 0..n {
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
        let shape: Vec<String> = dims.iter().map(|d| d.to_string()).collect();
        header.push_str(&format!(
            "\"{name}\":{{\"dtype\":\"F32\",\"shape\":[{}],\"data_offsets\":[{begin},{}]}}",
            shape.join(","),
            data.len()
        ));
        if i + 1 < specs.len() {
            header.push(',');
        }
    }
    header.push('}');
    while !(8 + header.len()).is_multiple_of(8) {
        header.push(' ');
    }
    let mut out = (header.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(&data);
    out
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
        dir_hidden: Dims::new(&[14, 7, 5]).unwrap(),
        mag_hidden: Dims::new(&[6]).unwrap(),
    }
}
