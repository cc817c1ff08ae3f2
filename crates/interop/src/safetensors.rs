//! A network's raw weights as safetensors: an 8-byte little-endian header length, a JSON header
//! naming every tensor (`dtype`, `shape`, `data_offsets` into the data), then the data.
//!
//! Tensors are named and shaped as PyTorch's `nn.Linear` holds them: `trunk.K.weight`
//! (`[n_out, n_in]`, row-major, so `nn`'s column-major weights are written transposed) and
//! `trunk.K.bias`, then `head.H.K.weight` / `head.H.K.bias` for head `H`'s layers, every head
//! included (a critic's value head too); a network's input map is folded into the layers that
//! read the input, so the tensors take the env's observation as it is. `__metadata__` holds
//! what the caller passes (the algorithm, each head's kind, the params version).

use nn::{LinearLayout, Network};

use crate::onnx::ExportError;

/// The safetensors file of `net` with `params`, with `metadata` in its header.
pub fn file(
    net: &Network,
    params: &[f32],
    metadata: &[(&str, String)],
) -> Result<Vec<u8>, ExportError> {
    if params.len() != net.n_params() {
        return Err(ExportError::ParamsLength {
            got: params.len(),
            want: net.n_params(),
        });
    }
    let (folded_net, folded_params) = net.fold_input_norm(params);
    let (net, params) = (&folded_net, &folded_params[..]);
    let mut named: Vec<(String, &LinearLayout)> = net
        .trunk_layers()
        .iter()
        .enumerate()
        .map(|(k, l)| (format!("trunk.{k}"), l))
        .collect();
    for h in 0..net.n_heads() {
        for (k, l) in net.head_layers(h).iter().enumerate() {
            named.push((format!("head.{h}.{k}"), l));
        }
    }
    let mut data: Vec<u8> = Vec::with_capacity(4 * params.len());
    let mut entries: Vec<String> = Vec::new();
    let mut push = |name: String, shape: &[usize], values: &mut dyn Iterator<Item = f32>| {
        let start = data.len();
        for v in values {
            data.extend_from_slice(&v.to_le_bytes());
        }
        let shape: Vec<String> = shape.iter().map(ToString::to_string).collect();
        entries.push(format!(
            "{}:{{\"dtype\":\"F32\",\"shape\":[{}],\"data_offsets\":[{start},{}]}}",
            json_string(&name),
            shape.join(","),
            data.len()
        ));
    };
    for (name, l) in &named {
        let w = &params[l.weights_offset..l.biases_offset];
        // Row-major [n_out, n_in]: element (o, i) is nn's w[i * n_out + o].
        let mut transposed =
            (0..l.n_out).flat_map(|o| (0..l.n_in).map(move |i| w[i * l.n_out + o]));
        push(
            format!("{name}.weight"),
            &[l.n_out, l.n_in],
            &mut transposed,
        );
        let b = &params[l.biases_offset..l.biases_offset + l.n_out];
        push(format!("{name}.bias"), &[l.n_out], &mut b.iter().copied());
    }
    // A free Gaussian head's log standard deviations, one per action component.
    for h in 0..net.n_heads() {
        let free = &params[net.head_free_params(h)];
        if !free.is_empty() {
            push(
                format!("head.{h}.log_std"),
                &[free.len()],
                &mut free.iter().copied(),
            );
        }
    }
    let meta: Vec<String> = metadata
        .iter()
        .map(|(k, v)| format!("{}:{}", json_string(k), json_string(v)))
        .collect();
    let mut header = format!(
        "{{\"__metadata__\":{{{}}},{}}}",
        meta.join(","),
        entries.join(",")
    );
    // The data starts 8-byte aligned (the format allows trailing spaces in the header).
    while header.len() % 8 != 0 {
        header.push(' ');
    }
    let mut out = Vec::with_capacity(8 + header.len() + data.len());
    out.extend_from_slice(&(header.len() as u64).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(&data);
    Ok(out)
}

/// `s` as a JSON string literal.
fn json_string(s: &str) -> String {
    let mut out = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 => out.push_str(&format!("\\u{:04x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use nn::{HeadKind, HeadSpec, Init, NetSpec};

    #[test]
    fn a_free_gaussian_heads_log_std_is_a_tensor_of_its_own() {
        let net = Network::new(NetSpec {
            n_inputs: 3,
            trunk: vec![],
            trunk_init: Init::HeUniform,
            heads: vec![HeadSpec {
                kind: HeadKind::Gaussian {
                    dim: 2,
                    std: nn::GaussianStd::Free,
                },
                hidden: vec![4],
                init: Init::HeUniform,
            }],
            input_norm: None,
        })
        .expect("net");
        let params: Vec<f32> = (0..net.n_params()).map(|i| i as f32).collect();
        let bytes = file(&net, &params, &[]).expect("file");
        let n = u64::from_le_bytes(bytes[..8].try_into().expect("8")) as usize;
        let header: serde_json::Value =
            serde_json::from_slice(&bytes[8..8 + n]).expect("the header is JSON");
        assert_eq!(
            bytes.len() - 8 - n,
            4 * params.len(),
            "every param written once"
        );
        assert_eq!(header["head.0.log_std"]["shape"], serde_json::json!([2]));
        let start = header["head.0.log_std"]["data_offsets"][0]
            .as_u64()
            .expect("offset") as usize;
        let first = &bytes[8 + n + start..8 + n + start + 4];
        let free = net.head_free_params(0);
        assert_eq!(
            f32::from_le_bytes(first.try_into().expect("4")),
            free.start as f32
        );
    }

    #[test]
    fn every_layer_is_named_shaped_and_transposed_as_pytorch_holds_it() {
        let net = Network::new(NetSpec {
            n_inputs: 3,
            trunk: vec![4],
            trunk_init: Init::HeUniform,
            heads: vec![
                HeadSpec {
                    kind: HeadKind::Policy { n_actions: 2 },
                    hidden: vec![],
                    init: Init::HeUniform,
                },
                HeadSpec {
                    kind: HeadKind::Value,
                    hidden: vec![5],
                    init: Init::HeUniform,
                },
            ],
            input_norm: None,
        })
        .expect("net");
        let params: Vec<f32> = (0..net.n_params()).map(|i| i as f32).collect();
        let bytes = file(&net, &params, &[("algo", "a2c \"x\"".into())]).expect("file");
        let n = u64::from_le_bytes(bytes[..8].try_into().expect("8")) as usize;
        assert_eq!((8 + n) % 8, 0, "data aligned");
        let header: serde_json::Value =
            serde_json::from_slice(&bytes[8..8 + n]).expect("the header is JSON");
        let data = &bytes[8 + n..];
        assert_eq!(data.len(), 4 * params.len());
        assert_eq!(header["__metadata__"]["algo"], "a2c \"x\"");
        let names: Vec<&str> = header
            .as_object()
            .expect("object")
            .keys()
            .map(String::as_str)
            .collect();
        for name in [
            "trunk.0.weight",
            "trunk.0.bias",
            "head.0.0.weight",
            "head.1.0.weight",
            "head.1.1.bias",
        ] {
            assert!(names.contains(&name), "{name} in {names:?}");
        }
        let at = |name: &str, index: usize| -> f32 {
            let start = header[name]["data_offsets"][0].as_u64().expect("offset") as usize;
            let b = &data[start + 4 * index..start + 4 * index + 4];
            f32::from_le_bytes(b.try_into().expect("4"))
        };
        let l = &net.trunk_layers()[0];
        assert_eq!(header["trunk.0.weight"]["shape"], serde_json::json!([4, 3]));
        // PyTorch's weight[o][i] is nn's column-major (o, i): w[i * n_out + o].
        for o in 0..4 {
            for i in 0..3 {
                assert_eq!(
                    at("trunk.0.weight", o * 3 + i),
                    params[l.weights_offset + i * 4 + o]
                );
            }
        }
        assert_eq!(at("trunk.0.bias", 2), params[l.biases_offset + 2]);
        let wrong = file(&net, &params[1..], &[]).expect_err("short params");
        assert!(wrong.to_string().contains("the network needs"), "{wrong}");
    }
}
