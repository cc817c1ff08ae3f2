//! A policy as an ONNX model: the trunk and the head that acts (Q values, or a softmax policy's
//! logits), for onnxruntime or any ONNX runtime.
//!
//! The graph (opset 13, IR version 7): input `obs` (float32, `[batch, n_inputs]`); one `Gemm`
//! per linear layer (`Y = X·W + b`, `W` as `[n_in, n_out]`, which is how `nn` stores a layer's
//! column-major `n_out × n_in` weights, so they are copied as they are), each hidden one followed
//! by `Relu`; a dueling head's aggregation `Q_a = V + A_a − mean(A)` as one `MatMul` by a
//! constant `[1 + n_actions, n_actions]` matrix (it is linear); outputs `q_values` or `logits`
//! (float32, `[batch, n_actions]`) and `action` (int64, `[batch]`: `ArgMax`, the first of equal
//! values, as fulcrum's greedy action is).
//!
//! A policy over continuous actions ([`continuous_model`]: SAC's Gaussian, TD3's deterministic
//! head) is exported as the action `fulcrum eval` plays: the same layers, the last one cut to the
//! means (a Gaussian's log σ follow them), then `Tanh` and the scaling to the env's box (`Mul`,
//! `Add`); outputs `mean` (before the squashing) and `action` (float32, `[batch, dim]`).

use nn::{HeadKind, LinearLayout, Network};

use crate::proto::Message;

/// The ONNX operator set the graph uses.
pub const OPSET: i64 = 13;
/// The IR version of that opset.
pub const IR_VERSION: i64 = 7;
/// The input's name.
pub const INPUT: &str = "obs";
/// The greedy action's output name.
pub const ACTION: &str = "action";

/// `TensorProto.DataType`.
const FLOAT: u64 = 1;
const INT64: u64 = 7;
/// `AttributeProto.AttributeType.INT`.
const ATTR_INT: u64 = 2;

/// Why a network cannot be exported.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ExportError {
    /// Params of another length than the network's.
    #[error("the params hold {got} values, the network needs {want}")]
    ParamsLength {
        /// Params given.
        got: usize,
        /// Params the network has.
        want: usize,
    },
    /// The first head does not choose actions.
    #[error("the network's first head is a state value, not a policy or Q values")]
    NotAPolicy,
    /// The first head is a Gaussian policy: its model is [`continuous_model`], with the box.
    #[error(
        "the network's first head is a Gaussian policy over continuous actions: export it with the env's action bounds"
    )]
    Gaussian,
    /// A Gaussian policy's model without the box its actions are scaled to, or with another.
    #[error("the action bounds have {got} components, the policy's actions {want}")]
    Bounds {
        /// Bounds given.
        got: usize,
        /// Components of the policy's actions.
        want: usize,
    },
}

/// The name of the acting head's output: `q_values` or `logits`.
pub fn output_name(kind: HeadKind) -> Option<&'static str> {
    match kind {
        HeadKind::Q { .. } | HeadKind::DuelingQ { .. } => Some("q_values"),
        HeadKind::Policy { .. } => Some("logits"),
        HeadKind::Value | HeadKind::Gaussian { .. } | HeadKind::Deterministic { .. } => None,
    }
}

fn tensor(name: &str, dims: &[i64], values: &[f32]) -> Message {
    let mut raw = Vec::with_capacity(4 * values.len());
    for v in values {
        raw.extend_from_slice(&v.to_le_bytes());
    }
    let mut t = Message::new();
    t.packed_int64s(1, dims)
        .varint(2, FLOAT)
        .string(8, name)
        .bytes_field(9, &raw);
    t
}

fn node(op: &str, inputs: &[&str], output: &str, attributes: &[(&str, i64)]) -> Message {
    let mut n = Message::new();
    for i in inputs {
        n.string(1, i);
    }
    n.string(2, output).string(3, output).string(4, op);
    for (name, value) in attributes {
        let mut a = Message::new();
        a.string(1, name).varint(20, ATTR_INT).int64(3, *value);
        n.message(5, &a);
    }
    n
}

/// A tensor's type: `elem_type` with dims given as a name (symbolic) or a size.
fn value_info(name: &str, elem_type: u64, dims: &[Result<i64, &str>]) -> Message {
    let mut shape = Message::new();
    for d in dims {
        let mut dim = Message::new();
        match d {
            Ok(size) => dim.int64(1, *size),
            Err(symbol) => dim.string(2, symbol),
        };
        shape.message(1, &dim);
    }
    let mut tensor_type = Message::new();
    tensor_type.varint(1, elem_type).message(2, &shape);
    let mut ty = Message::new();
    ty.message(1, &tensor_type);
    let mut v = Message::new();
    v.string(1, name).message(2, &ty);
    v
}

/// The ONNX model of `net` with `params`; `doc` becomes the model's doc string (what trained it).
/// A network's input map is folded into the layers that read the input
/// ([`Network::fold_input_norm`]): the model takes the env's observation as it is.
pub fn model(net: &Network, params: &[f32], doc: &str) -> Result<Vec<u8>, ExportError> {
    if params.len() != net.n_params() {
        return Err(ExportError::ParamsLength {
            got: params.len(),
            want: net.n_params(),
        });
    }
    let (folded_net, folded_params) = net.fold_input_norm(params);
    let (net, params) = (&folded_net, &folded_params[..]);
    let kind = net.head_kind(0);
    if matches!(
        kind,
        HeadKind::Gaussian { .. } | HeadKind::Deterministic { .. }
    ) {
        return Err(ExportError::Gaussian);
    }
    let output = output_name(kind).ok_or(ExportError::NotAPolicy)?;
    let n_actions = kind.output_len() as i64;
    let layers: Vec<&LinearLayout> = net
        .trunk_layers()
        .iter()
        .chain(net.head_layers(0))
        .collect();
    let mut graph = Message::new();
    let last_width = layers[layers.len() - 1].n_out;
    // A dueling head's last layer feeds its aggregation; every other's is the output.
    let last_name = if matches!(kind, HeadKind::DuelingQ { .. }) {
        None
    } else {
        Some(output)
    };
    let x = gemm_layers(&mut graph, params, &layers, last_width, last_name);
    if let HeadKind::DuelingQ { n_actions } = kind {
        // Row 0 is V (added to every action), rows 1.. the advantages (each minus their mean).
        let a = n_actions;
        let mut m = vec![0.0f32; (1 + a) * a];
        for col in 0..a {
            m[col] = 1.0;
            for k in 0..a {
                m[(1 + k) * a + col] = f32::from(u8::from(k == col)) - 1.0 / a as f32;
            }
        }
        graph.message(
            5,
            &tensor("dueling.aggregation", &[1 + a as i64, a as i64], &m),
        );
        graph.message(
            1,
            &node("MatMul", &[&x, "dueling.aggregation"], output, &[]),
        );
    }
    graph.message(
        1,
        &node("ArgMax", &[output], ACTION, &[("axis", 1), ("keepdims", 0)]),
    );
    graph.string(2, "fulcrum_policy");
    graph.message(
        11,
        &value_info(
            INPUT,
            FLOAT,
            &[Err("batch"), Ok(net.spec().n_inputs as i64)],
        ),
    );
    graph.message(
        12,
        &value_info(output, FLOAT, &[Err("batch"), Ok(n_actions)]),
    );
    graph.message(12, &value_info(ACTION, INT64, &[Err("batch")]));
    Ok(finish(graph, doc))
}

/// One `Gemm` per layer of `layers` (a `Relu` after each hidden one) from the input into
/// `graph`, the last layer cut to its first `last_width` outputs and named `last_name` (or
/// `layer{i}`); returns the name of the last node's output.
fn gemm_layers(
    graph: &mut Message,
    params: &[f32],
    layers: &[&LinearLayout],
    last_width: usize,
    last_name: Option<&str>,
) -> String {
    let mut x = INPUT.to_owned();
    let last = layers.len() - 1;
    for (i, layer) in layers.iter().enumerate() {
        let (w, b) = (format!("layer{i}.W"), format!("layer{i}.b"));
        let weights = &params[layer.weights_offset..layer.biases_offset];
        let biases = &params[layer.biases_offset..layer.biases_offset + layer.n_out];
        // `[n_in, n_out]` as nn stores it (element (i, o) at `i·n_out + o`), the first
        // `n_out` columns kept.
        let n_out = if i == last { last_width } else { layer.n_out };
        let kept: Vec<f32> = (0..layer.n_in)
            .flat_map(|r| {
                weights[r * layer.n_out..r * layer.n_out + n_out]
                    .iter()
                    .copied()
            })
            .collect();
        graph.message(5, &tensor(&w, &[layer.n_in as i64, n_out as i64], &kept));
        graph.message(5, &tensor(&b, &[n_out as i64], &biases[..n_out]));
        let y = match (i == last, last_name) {
            (true, Some(name)) => name.to_owned(),
            _ => format!("layer{i}"),
        };
        graph.message(1, &node("Gemm", &[&x, &w, &b], &y, &[]));
        x = y;
        if layer.relu {
            let y = format!("layer{i}.relu");
            graph.message(1, &node("Relu", &[&x], &y, &[]));
            x = y;
        }
    }
    x
}

/// The model message around `graph`.
fn finish(graph: Message, doc: &str) -> Vec<u8> {
    let mut opset = Message::new();
    opset.string(1, "").int64(2, OPSET);
    let mut m = Message::new();
    m.int64(1, IR_VERSION)
        .string(2, "fulcrum")
        .string(3, env!("CARGO_PKG_VERSION"))
        .string(6, doc)
        .message(7, &graph)
        .message(8, &opset);
    m.into_bytes()
}

/// A continuous policy whose action is its mean clipped to the box (a Gaussian with a free log
/// σ: A2C's and PPO's), not the tanh of it scaled to the box (SAC's, TD3's).
pub fn is_clipped(kind: HeadKind) -> bool {
    matches!(
        kind,
        HeadKind::Gaussian {
            std: nn::GaussianStd::Free,
            ..
        }
    )
}

/// The name of a Gaussian policy's means in its model.
pub const MEAN: &str = "mean";

/// The ONNX model of a continuous policy `net` with `params`, what evaluation plays: `tanh(μ)`
/// scaled to `[low, high]` per component (SAC's Gaussian's mode, TD3's deterministic action), or
/// for a Gaussian whose log σ is a free parameter (A2C's, PPO's: a policy in the env's own
/// units) `μ` clipped to `[low, high]`; the input map folded in as [`model`] folds it.
pub fn continuous_model(
    net: &Network,
    params: &[f32],
    doc: &str,
    low: &[f32],
    high: &[f32],
) -> Result<Vec<u8>, ExportError> {
    if params.len() != net.n_params() {
        return Err(ExportError::ParamsLength {
            got: params.len(),
            want: net.n_params(),
        });
    }
    let (HeadKind::Gaussian { dim, .. } | HeadKind::Deterministic { dim }) = net.head_kind(0)
    else {
        return Err(ExportError::NotAPolicy);
    };
    if low.len() != dim || high.len() != dim {
        return Err(ExportError::Bounds {
            got: low.len().min(high.len()),
            want: dim,
        });
    }
    let (folded_net, folded_params) = net.fold_input_norm(params);
    let (net, params) = (&folded_net, &folded_params[..]);
    let layers: Vec<&LinearLayout> = net
        .trunk_layers()
        .iter()
        .chain(net.head_layers(0))
        .collect();
    let mut graph = Message::new();
    // The last layer's first `dim` outputs are the means (a Gaussian's log σ follow them).
    gemm_layers(&mut graph, params, &layers, dim, Some(MEAN));
    if is_clipped(net.head_kind(0)) {
        // a = min(max(μ, low), high), broadcast over the batch.
        graph.message(5, &tensor("action.low", &[dim as i64], low));
        graph.message(5, &tensor("action.high", &[dim as i64], high));
        graph.message(1, &node("Max", &[MEAN, "action.low"], "floored", &[]));
        graph.message(1, &node("Min", &["floored", "action.high"], ACTION, &[]));
    } else {
        // a = low + (tanh μ + 1)/2 · (high − low) = tanh μ · half + middle.
        let half: Vec<f32> = low.iter().zip(high).map(|(l, h)| (h - l) * 0.5).collect();
        let middle: Vec<f32> = low.iter().zip(high).map(|(l, h)| (h + l) * 0.5).collect();
        graph.message(5, &tensor("action.half", &[dim as i64], &half));
        graph.message(5, &tensor("action.middle", &[dim as i64], &middle));
        graph.message(1, &node("Tanh", &[MEAN], "squashed", &[]));
        graph.message(1, &node("Mul", &["squashed", "action.half"], "scaled", &[]));
        graph.message(1, &node("Add", &["scaled", "action.middle"], ACTION, &[]));
    }
    graph.string(2, "fulcrum_policy");
    graph.message(
        11,
        &value_info(
            INPUT,
            FLOAT,
            &[Err("batch"), Ok(net.spec().n_inputs as i64)],
        ),
    );
    graph.message(
        12,
        &value_info(MEAN, FLOAT, &[Err("batch"), Ok(dim as i64)]),
    );
    graph.message(
        12,
        &value_info(ACTION, FLOAT, &[Err("batch"), Ok(dim as i64)]),
    );
    Ok(finish(graph, doc))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nn::{HeadSpec, Init, NetSpec};

    fn net(kind: HeadKind) -> Network {
        Network::new(NetSpec {
            n_inputs: 4,
            trunk: vec![8],
            trunk_init: Init::HeUniform,
            heads: vec![HeadSpec {
                kind,
                hidden: vec![],
                init: Init::HeUniform,
            }],
            input_norm: None,
        })
        .expect("net")
    }

    fn contains(haystack: &[u8], needle: &str) -> bool {
        haystack
            .windows(needle.len())
            .any(|w| w == needle.as_bytes())
    }

    // onnxruntime runs the models (tests/integration/interop.rs); here, what is in them.
    #[test]
    fn a_model_names_its_version_opset_input_outputs_and_refuses_a_value_head() {
        let n = net(HeadKind::DuelingQ { n_actions: 2 });
        let params = vec![0.5; n.n_params()];
        let bytes = model(&n, &params, "test").expect("model");
        assert_eq!(bytes[..2], [0x08, IR_VERSION as u8], "ir_version first");
        for name in [
            INPUT, "q_values", ACTION, "Gemm", "Relu", "MatMul", "ArgMax",
        ] {
            assert!(contains(&bytes, name), "{name}");
        }
        let p = net(HeadKind::Policy { n_actions: 2 });
        let bytes = model(&p, &vec![0.0; p.n_params()], "").expect("model");
        assert!(contains(&bytes, "logits") && !contains(&bytes, "MatMul"));
        let v = net(HeadKind::Value);
        assert_eq!(
            model(&v, &vec![0.0; v.n_params()], ""),
            Err(ExportError::NotAPolicy)
        );
        let g = net(HeadKind::Gaussian {
            dim: 1,
            std: nn::GaussianStd::FromState,
        });
        let zeros = vec![0.0; g.n_params()];
        assert_eq!(model(&g, &zeros, ""), Err(ExportError::Gaussian));
        let bytes = continuous_model(&g, &zeros, "", &[-2.0], &[2.0]).expect("model");
        for name in [INPUT, MEAN, ACTION, "Tanh", "Mul", "Add"] {
            assert!(contains(&bytes, name), "{name}");
        }
        assert_eq!(
            continuous_model(&g, &zeros, "", &[-2.0, -1.0], &[2.0, 1.0]),
            Err(ExportError::Bounds { got: 2, want: 1 })
        );
        assert_eq!(
            continuous_model(&p, &vec![0.0; p.n_params()], "", &[-2.0], &[2.0]),
            Err(ExportError::NotAPolicy)
        );
        assert!(matches!(
            model(&p, &[], ""),
            Err(ExportError::ParamsLength { got: 0, .. })
        ));
    }
}
