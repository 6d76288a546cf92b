//! A policy as an ONNX model: the actor with the observation normaliser in the graph,
//! the mean action out, the policy file's header as the model's `metadata_props`.
//!
//! The graph, for a batch `obs [N, obs_dim]` (float32):
//! `Sub(obs_mean) -> Mul(obs_scale) -> Clip(-10, 10)` (the normaliser, when the policy was
//! trained with one), then per layer `Gemm(W, b, transB = 1)` with `Tanh` after each
//! hidden layer, giving `action [N, 12]`: the Gaussian's mean, raw (clip it to [-1, 1]
//! before use, as every astrodog command does). Opset 13, IR version 8: what
//! onnxruntime, tract and the ONNX tools of the last years read.
//!
//! The messages below are the subset of `onnx.proto` the graph uses, with its field
//! numbers, encoded by prost.

use prost::Message;

use crate::files::Policy;
use crate::ppo::OBS_CLIP;

/// `TensorProto.DataType.FLOAT`.
const FLOAT: i32 = 1;
/// `AttributeProto.AttributeType` values used here.
const ATTR_FLOAT: i32 = 1;
const ATTR_INT: i32 = 2;
/// The IR version and default-domain opset written.
pub const ONNX_IR_VERSION: i64 = 8;
/// The opset of the default domain the graph uses.
pub const ONNX_OPSET: i64 = 13;

#[derive(Clone, PartialEq, Message)]
struct ModelProto {
    #[prost(int64, tag = "1")]
    ir_version: i64,
    #[prost(string, tag = "2")]
    producer_name: String,
    #[prost(string, tag = "3")]
    producer_version: String,
    #[prost(string, tag = "6")]
    doc_string: String,
    #[prost(message, optional, tag = "7")]
    graph: Option<GraphProto>,
    #[prost(message, repeated, tag = "8")]
    opset_import: Vec<OperatorSetIdProto>,
    #[prost(message, repeated, tag = "14")]
    metadata_props: Vec<StringStringEntryProto>,
}

#[derive(Clone, PartialEq, Message)]
struct OperatorSetIdProto {
    #[prost(string, tag = "1")]
    domain: String,
    #[prost(int64, tag = "2")]
    version: i64,
}

#[derive(Clone, PartialEq, Message)]
struct StringStringEntryProto {
    #[prost(string, tag = "1")]
    key: String,
    #[prost(string, tag = "2")]
    value: String,
}

#[derive(Clone, PartialEq, Message)]
struct GraphProto {
    #[prost(message, repeated, tag = "1")]
    node: Vec<NodeProto>,
    #[prost(string, tag = "2")]
    name: String,
    #[prost(message, repeated, tag = "5")]
    initializer: Vec<TensorProto>,
    #[prost(string, tag = "10")]
    doc_string: String,
    #[prost(message, repeated, tag = "11")]
    input: Vec<ValueInfoProto>,
    #[prost(message, repeated, tag = "12")]
    output: Vec<ValueInfoProto>,
}

#[derive(Clone, PartialEq, Message)]
struct NodeProto {
    #[prost(string, repeated, tag = "1")]
    input: Vec<String>,
    #[prost(string, repeated, tag = "2")]
    output: Vec<String>,
    #[prost(string, tag = "3")]
    name: String,
    #[prost(string, tag = "4")]
    op_type: String,
    #[prost(message, repeated, tag = "5")]
    attribute: Vec<AttributeProto>,
}

#[derive(Clone, PartialEq, Message)]
struct AttributeProto {
    #[prost(string, tag = "1")]
    name: String,
    #[prost(float, tag = "2")]
    f: f32,
    #[prost(int64, tag = "3")]
    i: i64,
    #[prost(int32, tag = "20")]
    r#type: i32,
}

#[derive(Clone, PartialEq, Message)]
struct TensorProto {
    #[prost(int64, repeated, tag = "1")]
    dims: Vec<i64>,
    #[prost(int32, tag = "2")]
    data_type: i32,
    #[prost(float, repeated, tag = "4")]
    float_data: Vec<f32>,
    #[prost(string, tag = "8")]
    name: String,
}

#[derive(Clone, PartialEq, Message)]
struct ValueInfoProto {
    #[prost(string, tag = "1")]
    name: String,
    #[prost(message, optional, tag = "2")]
    r#type: Option<TypeProto>,
    #[prost(string, tag = "3")]
    doc_string: String,
}

#[derive(Clone, PartialEq, Message)]
struct TypeProto {
    #[prost(message, optional, tag = "1")]
    tensor_type: Option<TensorTypeProto>,
}

#[derive(Clone, PartialEq, Message)]
struct TensorTypeProto {
    #[prost(int32, tag = "1")]
    elem_type: i32,
    #[prost(message, optional, tag = "2")]
    shape: Option<TensorShapeProto>,
}

#[derive(Clone, PartialEq, Message)]
struct TensorShapeProto {
    #[prost(message, repeated, tag = "1")]
    dim: Vec<Dimension>,
}

#[derive(Clone, PartialEq, Message)]
struct Dimension {
    #[prost(int64, tag = "1")]
    dim_value: i64,
    #[prost(string, tag = "2")]
    dim_param: String,
}

fn tensor(name: &str, dims: &[usize], data: Vec<f32>) -> TensorProto {
    TensorProto {
        dims: dims.iter().map(|&d| d as i64).collect(),
        data_type: FLOAT,
        float_data: data,
        name: name.into(),
    }
}

/// A float tensor of shape `[batch, width]`, the batch named `N`.
fn batch_input(name: &str, width: usize, doc: &str) -> ValueInfoProto {
    ValueInfoProto {
        name: name.into(),
        r#type: Some(TypeProto {
            tensor_type: Some(TensorTypeProto {
                elem_type: FLOAT,
                shape: Some(TensorShapeProto {
                    dim: vec![
                        Dimension {
                            dim_value: 0,
                            dim_param: "N".into(),
                        },
                        Dimension {
                            dim_value: width as i64,
                            dim_param: String::new(),
                        },
                    ],
                }),
            }),
        }),
        doc_string: doc.into(),
    }
}

fn node(op: &str, inputs: &[&str], output: &str, attribute: Vec<AttributeProto>) -> NodeProto {
    NodeProto {
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: vec![output.into()],
        name: output.into(),
        op_type: op.into(),
        attribute,
    }
}

fn int_attr(name: &str, i: i64) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        f: 0.0,
        i,
        r#type: ATTR_INT,
    }
}

fn float_attr(name: &str, f: f32) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        f,
        i: 0,
        r#type: ATTR_FLOAT,
    }
}

impl Policy {
    /// The policy as an ONNX model (see the module's documentation), with `metadata`
    /// (key, value) as its `metadata_props`.
    pub fn to_onnx(&self, metadata: &[(String, String)]) -> Vec<u8> {
        let shape = self.actor_shape();
        let params = self.actor_params();
        let mut nodes = Vec::new();
        let mut init = Vec::new();
        let mut x = "obs".to_string();
        if let Some((shift, scale)) = self.normalizer() {
            init.push(tensor("obs_mean", &[shift.len()], shift.to_vec()));
            init.push(tensor("obs_scale", &[scale.len()], scale.to_vec()));
            nodes.push(node("Sub", &["obs", "obs_mean"], "obs_centred", vec![]));
            nodes.push(node(
                "Mul",
                &["obs_centred", "obs_scale"],
                "obs_scaled",
                vec![],
            ));
            // Clip-13 takes its bounds as inputs
            init.push(tensor("obs_clip_min", &[], vec![-OBS_CLIP]));
            init.push(tensor("obs_clip_max", &[], vec![OBS_CLIP]));
            nodes.push(node(
                "Clip",
                &["obs_scaled", "obs_clip_min", "obs_clip_max"],
                "obs_normalised",
                vec![],
            ));
            x = "obs_normalised".into();
        }
        let layers = shape.layers();
        for l in 0..layers {
            let (i, o) = shape.layer_dims(l);
            let (w, b) = (format!("actor.{l}.weight"), format!("actor.{l}.bias"));
            init.push(tensor(&w, &[o, i], params[shape.weight_range(l)].to_vec()));
            init.push(tensor(&b, &[o], params[shape.bias_range(l)].to_vec()));
            let last = l + 1 == layers;
            let y = if last {
                "action".to_string()
            } else {
                format!("actor.{l}.linear")
            };
            nodes.push(node(
                "Gemm",
                &[&x, &w, &b],
                &y,
                vec![
                    float_attr("alpha", 1.0),
                    float_attr("beta", 1.0),
                    int_attr("transB", 1),
                ],
            ));
            x = y;
            if !last {
                let h = format!("actor.{l}.tanh");
                nodes.push(node("Tanh", &[&x], &h, vec![]));
                x = h;
            }
        }
        let graph = GraphProto {
            node: nodes,
            name: "astrodog_actor".into(),
            initializer: init,
            doc_string: "astrodog's actor: observation normaliser, tanh MLP, mean action".into(),
            input: vec![batch_input(
                "obs",
                shape.input(),
                "observations, one row each, in the policy's observation_layout",
            )],
            output: vec![batch_input(
                "action",
                shape.output(),
                "mean action per row, raw: clip to [-1, 1]; joint order joint_names",
            )],
        };
        ModelProto {
            ir_version: ONNX_IR_VERSION,
            producer_name: "astrodog".into(),
            producer_version: env!("CARGO_PKG_VERSION").into(),
            doc_string: "An astrodog attitude policy (astrodog export --onnx)".into(),
            graph: Some(graph),
            opset_import: vec![OperatorSetIdProto {
                domain: String::new(),
                version: ONNX_OPSET,
            }],
            metadata_props: metadata
                .iter()
                .map(|(k, v)| StringStringEntryProto {
                    key: k.clone(),
                    value: v.clone(),
                })
                .collect(),
        }
        .encode_to_vec()
    }

    /// Writes [`Policy::to_onnx`] to `path` (atomically: a temporary file renamed into
    /// place) with the policy file's whole header as metadata (decimation, control
    /// rate, attitude encoding, joint names and order, observation and action layout,
    /// the training config). Returns the bytes written.
    pub fn export_onnx(&self, path: &std::path::Path) -> Result<usize, crate::PpoError> {
        let meta: Vec<(String, String)> = self
            .metadata()
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        let bytes = self.to_onnx(&meta);
        crate::files::write_atomic(path, &bytes)?;
        Ok(bytes.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ppo::normalizer_f32;

    /// The model decodes with the same messages and holds the actor as loaded: the
    /// weights bit for bit, one Gemm per layer, Tanh between, the metadata.
    #[test]
    fn the_model_holds_the_actor_and_the_metadata() {
        let p = Policy::random_for_tests(7, &[16, 16], 5, true);
        let bytes = p.to_onnx(&[("decimation".into(), "8".into())]);
        let m = ModelProto::decode(bytes.as_slice()).unwrap();
        assert_eq!(m.ir_version, ONNX_IR_VERSION);
        assert_eq!(m.opset_import[0].version, ONNX_OPSET);
        assert_eq!(m.metadata_props[0].key, "decimation");
        let g = m.graph.unwrap();
        let ops: Vec<&str> = g.node.iter().map(|n| n.op_type.as_str()).collect();
        assert_eq!(
            ops,
            ["Sub", "Mul", "Clip", "Gemm", "Tanh", "Gemm", "Tanh", "Gemm"]
        );
        assert_eq!(g.output[0].name, "action");
        let w0 = g
            .initializer
            .iter()
            .find(|t| t.name == "actor.0.weight")
            .unwrap();
        assert_eq!(w0.dims, [16, 7]);
        let shape = p.actor_shape();
        assert_eq!(w0.float_data, p.actor_params()[shape.weight_range(0)]);
        let scale = g
            .initializer
            .iter()
            .find(|t| t.name == "obs_scale")
            .unwrap();
        assert_eq!(
            scale.float_data,
            normalizer_f32(p.obs_stats().0, p.obs_stats().1).1
        );
    }

    #[test]
    fn without_a_normaliser_the_observation_goes_straight_in() {
        let p = Policy::random_for_tests(4, &[8], 3, false);
        let g = ModelProto::decode(p.to_onnx(&[]).as_slice())
            .unwrap()
            .graph
            .unwrap();
        assert_eq!(g.node[0].op_type, "Gemm");
        assert_eq!(g.node[0].input[0], "obs");
    }
}
