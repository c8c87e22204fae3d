//! A policy as an ONNX model (`policy.onnx`): the documented forward pass of
//! [`crate::policy`] as one graph, observation in, action out, for runtimes outside liayn
//! (onnxruntime in a ros2_control controller, TensorRT, ...).
//!
//! | | name | type | shape |
//! |---|---|---|---|
//! | input | `observation` | float64 (or float32) | `[batch, n]` |
//! | output | `action` | float64 (or float32) | `[batch, m]` |
//!
//! The graph (opset 17): `Sub`, `Div`, `Clip` (the observation normaliser, if the policy
//! normalises), then per hidden layer `Gemm` (`transB = 1`), `LayerNormalization`
//! (axis -1) and `Relu`, then `Gemm`, `Tanh`, `Mul`, `Add` (the squashing into the action
//! bounds). A policy trained with the absorbing-state flag sees `[x, 0]` for every real
//! observation; the flag's column of the first weight matrix multiplies that 0, so it is left
//! out and the model takes the environment's observation as it is.
//!
//! float64 (the default) keeps the weights exactly and matches the documented forward to
//! rounding (and ROS's `float64` joint states and commands); float32 halves the model for
//! runtimes that want it. The metadata (`metadata_props`) carries the policy file's keys.
//!
//! The protobuf is written here by hand (the few messages of `onnx.proto3` a model needs)
//! rather than through a code generator: field numbers are the `onnx.proto3` ones, named in
//! [`field`]. `tests/python/test_onnx.py` loads the result with `onnx.checker` and runs it
//! with onnxruntime against the NumPy forward.

use std::collections::BTreeMap;

/// Element type of the model's tensors.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum OnnxDtype {
    #[default]
    Float64,
    Float32,
}

impl OnnxDtype {
    /// `TensorProto.DataType`.
    fn code(self) -> i64 {
        match self {
            OnnxDtype::Float32 => 1,
            OnnxDtype::Float64 => 11,
        }
    }

    fn bytes(self, values: &[f64]) -> Vec<u8> {
        match self {
            OnnxDtype::Float32 => values.iter().flat_map(|v| (*v as f32).to_le_bytes()).collect(),
            OnnxDtype::Float64 => values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        }
    }
}

impl std::str::FromStr for OnnxDtype {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "float64" | "double" => Ok(OnnxDtype::Float64),
            "float32" | "float" => Ok(OnnxDtype::Float32),
            _ => Err(format!("`{s}`: the ONNX element type is float64 or float32")),
        }
    }
}

/// One layer of the actor: `W` is `[out, inp]`, row-major.
#[derive(Clone, Debug)]
pub struct Layer<T = f64> {
    pub weight: Vec<T>,
    pub out: usize,
    pub inp: usize,
    pub bias: Vec<T>,
    /// LayerNorm gain and shift (hidden layers).
    pub layer_norm: Option<(Vec<T>, Vec<T>)>,
}

impl Layer<f32> {
    /// The same layer in float64 (every float32 converts exactly).
    pub fn widened(self) -> Layer {
        let wide = |v: Vec<f32>| v.into_iter().map(f64::from).collect::<Vec<f64>>();
        Layer {
            weight: wide(self.weight),
            out: self.out,
            inp: self.inp,
            bias: wide(self.bias),
            layer_norm: self.layer_norm.map(|(g, s)| (wide(g), wide(s))),
        }
    }
}

/// What the graph is made from (see [`crate::policy::Policy::export_onnx`]).
#[derive(Clone, Debug)]
pub struct PolicyGraph {
    pub obs_dim: usize,
    /// `(mean, sqrt(var + 1e-8), clip)` of the normaliser, if the policy normalises.
    pub normalizer: Option<(Vec<f64>, Vec<f64>, f64)>,
    /// Input layer first; the first layer's input may be `obs_dim + 1` (the absorbing flag).
    pub layers: Vec<Layer>,
    pub layer_norm_eps: f64,
    pub low: Vec<f64>,
    pub high: Vec<f64>,
    pub metadata: BTreeMap<String, String>,
}

/// Field numbers of `onnx.proto3`.
mod field {
    pub const MODEL_IR_VERSION: u32 = 1;
    pub const MODEL_PRODUCER_NAME: u32 = 2;
    pub const MODEL_PRODUCER_VERSION: u32 = 3;
    pub const MODEL_DOC_STRING: u32 = 6;
    pub const MODEL_GRAPH: u32 = 7;
    pub const MODEL_OPSET_IMPORT: u32 = 8;
    pub const MODEL_METADATA_PROPS: u32 = 14;
    pub const OPSET_VERSION: u32 = 2;
    pub const ENTRY_KEY: u32 = 1;
    pub const ENTRY_VALUE: u32 = 2;
    pub const GRAPH_NODE: u32 = 1;
    pub const GRAPH_NAME: u32 = 2;
    pub const GRAPH_INITIALIZER: u32 = 5;
    pub const GRAPH_INPUT: u32 = 11;
    pub const GRAPH_OUTPUT: u32 = 12;
    pub const NODE_INPUT: u32 = 1;
    pub const NODE_OUTPUT: u32 = 2;
    pub const NODE_NAME: u32 = 3;
    pub const NODE_OP_TYPE: u32 = 4;
    pub const NODE_ATTRIBUTE: u32 = 5;
    pub const ATTR_NAME: u32 = 1;
    pub const ATTR_F: u32 = 2;
    pub const ATTR_I: u32 = 3;
    pub const ATTR_TYPE: u32 = 20;
    pub const TENSOR_DIMS: u32 = 1;
    pub const TENSOR_DATA_TYPE: u32 = 2;
    pub const TENSOR_NAME: u32 = 8;
    pub const TENSOR_RAW_DATA: u32 = 9;
    pub const VALUE_NAME: u32 = 1;
    pub const VALUE_TYPE: u32 = 2;
    pub const TYPE_TENSOR: u32 = 1;
    pub const TENSOR_TYPE_ELEM: u32 = 1;
    pub const TENSOR_TYPE_SHAPE: u32 = 2;
    pub const SHAPE_DIM: u32 = 1;
    pub const DIM_VALUE: u32 = 1;
    pub const DIM_PARAM: u32 = 2;
}

/// `AttributeProto.AttributeType`.
const ATTR_FLOAT: i64 = 1;
const ATTR_INT: i64 = 2;
/// The IR version of ONNX 1.12, the first with opset 17.
const IR_VERSION: i64 = 8;
const OPSET: i64 = 17;

/// A protobuf message being written.
#[derive(Default)]
struct Msg(Vec<u8>);

impl Msg {
    fn varint(&mut self, mut v: u64) {
        while v >= 0x80 {
            self.0.push((v as u8) | 0x80);
            v >>= 7;
        }
        self.0.push(v as u8);
    }
    fn key(&mut self, field: u32, wire: u8) {
        self.varint((u64::from(field) << 3) | u64::from(wire));
    }
    fn int(&mut self, field: u32, v: i64) -> &mut Self {
        self.key(field, 0);
        self.varint(v as u64);
        self
    }
    fn float(&mut self, field: u32, v: f32) -> &mut Self {
        self.key(field, 5);
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn bytes(&mut self, field: u32, v: &[u8]) -> &mut Self {
        self.key(field, 2);
        self.varint(v.len() as u64);
        self.0.extend_from_slice(v);
        self
    }
    fn str(&mut self, field: u32, v: &str) -> &mut Self {
        self.bytes(field, v.as_bytes())
    }
    fn msg(&mut self, field: u32, m: &Msg) -> &mut Self {
        self.bytes(field, &m.0)
    }
}

/// The graph under construction: nodes and initialisers.
struct Builder {
    dtype: OnnxDtype,
    nodes: Vec<Msg>,
    initializers: Vec<Msg>,
}

impl Builder {
    fn constant(&mut self, name: &str, dims: &[usize], values: &[f64]) -> String {
        assert_eq!(dims.iter().product::<usize>(), values.len(), "{name}");
        let mut t = Msg::default();
        for d in dims {
            t.int(field::TENSOR_DIMS, *d as i64);
        }
        t.int(field::TENSOR_DATA_TYPE, self.dtype.code())
            .str(field::TENSOR_NAME, name)
            .bytes(field::TENSOR_RAW_DATA, &self.dtype.bytes(values));
        self.initializers.push(t);
        name.to_owned()
    }

    /// A node `op(inputs) -> output`, with attributes; returns the output's name.
    fn node(&mut self, op: &str, inputs: &[&str], output: &str, attrs: &[(&str, Attr)]) -> String {
        let mut n = Msg::default();
        for i in inputs {
            n.str(field::NODE_INPUT, i);
        }
        n.str(field::NODE_OUTPUT, output)
            .str(field::NODE_NAME, output)
            .str(field::NODE_OP_TYPE, op);
        for (name, value) in attrs {
            let mut a = Msg::default();
            a.str(field::ATTR_NAME, name);
            match value {
                Attr::Int(i) => a.int(field::ATTR_I, *i).int(field::ATTR_TYPE, ATTR_INT),
                Attr::Float(f) => a.float(field::ATTR_F, *f).int(field::ATTR_TYPE, ATTR_FLOAT),
            };
            n.msg(field::NODE_ATTRIBUTE, &a);
        }
        self.nodes.push(n);
        output.to_owned()
    }
}

enum Attr {
    Int(i64),
    Float(f32),
}

/// `ValueInfoProto` of a `[batch, width]` tensor.
fn value_info(name: &str, dtype: OnnxDtype, width: usize) -> Msg {
    let mut batch = Msg::default();
    batch.str(field::DIM_PARAM, "batch");
    let mut cols = Msg::default();
    cols.int(field::DIM_VALUE, width as i64);
    let mut shape = Msg::default();
    shape.msg(field::SHAPE_DIM, &batch).msg(field::SHAPE_DIM, &cols);
    let mut tensor = Msg::default();
    tensor
        .int(field::TENSOR_TYPE_ELEM, dtype.code())
        .msg(field::TENSOR_TYPE_SHAPE, &shape);
    let mut ty = Msg::default();
    ty.msg(field::TYPE_TENSOR, &tensor);
    let mut v = Msg::default();
    v.str(field::VALUE_NAME, name).msg(field::VALUE_TYPE, &ty);
    v
}

/// The serialized `ModelProto` of `policy`.
pub fn model_bytes(policy: &PolicyGraph, dtype: OnnxDtype) -> Vec<u8> {
    let n = policy.obs_dim;
    let m = policy.low.len();
    let mut b = Builder {
        dtype,
        nodes: Vec::new(),
        initializers: Vec::new(),
    };
    let mut x = "observation".to_owned();
    if let Some((mean, std, clip)) = &policy.normalizer {
        let mean = b.constant("obs_mean", &[n], mean);
        let std = b.constant("obs_std", &[n], std);
        let lo = b.constant("obs_clip_low", &[], &[-clip]);
        let hi = b.constant("obs_clip_high", &[], &[*clip]);
        let centred = b.node("Sub", &[&x, &mean], "obs_centred", &[]);
        let scaled = b.node("Div", &[&centred, &std], "obs_scaled", &[]);
        x = b.node("Clip", &[&scaled, &lo, &hi], "obs_normalized", &[]);
    }
    let last = policy.layers.len() - 1;
    for (i, layer) in policy.layers.iter().enumerate() {
        // The absorbing flag's column multiplies 0 for every environment observation.
        let keep = if i == 0 { n } else { layer.inp };
        let weight: Vec<f64> = layer
            .weight
            .chunks_exact(layer.inp)
            .flat_map(|row| row[..keep].iter().copied())
            .collect();
        let w = b.constant(&format!("l{i}_weight"), &[layer.out, keep], &weight);
        let bias = b.constant(&format!("l{i}_bias"), &[layer.out], &layer.bias);
        let h = b.node(
            "Gemm",
            &[&x, &w, &bias],
            &format!("l{i}_linear"),
            &[("transB", Attr::Int(1))],
        );
        x = match (&layer.layer_norm, i == last) {
            (Some((gain, shift)), false) => {
                let g = b.constant(&format!("l{i}_ln_gain"), &[layer.out], gain);
                let s = b.constant(&format!("l{i}_ln_shift"), &[layer.out], shift);
                let eps = Attr::Float(policy.layer_norm_eps as f32);
                let normed = b.node(
                    "LayerNormalization",
                    &[&h, &g, &s],
                    &format!("l{i}_layer_norm"),
                    &[("axis", Attr::Int(-1)), ("epsilon", eps)],
                );
                b.node("Relu", &[&normed], &format!("l{i}_relu"), &[])
            }
            _ => h,
        };
    }
    let half: Vec<f64> = policy
        .high
        .iter()
        .zip(&policy.low)
        .map(|(h, l)| (h - l) / 2.0)
        .collect();
    let mid: Vec<f64> = policy
        .high
        .iter()
        .zip(&policy.low)
        .map(|(h, l)| (h + l) / 2.0)
        .collect();
    let half = b.constant("action_half_range", &[m], &half);
    let mid = b.constant("action_mid", &[m], &mid);
    let squashed = b.node("Tanh", &[&x], "squashed", &[]);
    let scaled = b.node("Mul", &[&squashed, &half], "action_scaled", &[]);
    b.node("Add", &[&scaled, &mid], "action", &[]);

    let mut graph = Msg::default();
    for node in &b.nodes {
        graph.msg(field::GRAPH_NODE, node);
    }
    graph.str(field::GRAPH_NAME, "liayn_policy");
    for t in &b.initializers {
        graph.msg(field::GRAPH_INITIALIZER, t);
    }
    graph
        .msg(field::GRAPH_INPUT, &value_info("observation", dtype, n))
        .msg(field::GRAPH_OUTPUT, &value_info("action", dtype, m));

    let mut opset = Msg::default();
    opset.int(field::OPSET_VERSION, OPSET);
    let mut model = Msg::default();
    model
        .int(field::MODEL_IR_VERSION, IR_VERSION)
        .str(field::MODEL_PRODUCER_NAME, "liayn")
        .str(field::MODEL_PRODUCER_VERSION, env!("CARGO_PKG_VERSION"))
        .str(
            field::MODEL_DOC_STRING,
            "liayn policy: observation [batch, n] in, action [batch, m] in the action bounds out",
        )
        .msg(field::MODEL_GRAPH, &graph)
        .msg(field::MODEL_OPSET_IMPORT, &opset);
    for (k, v) in &policy.metadata {
        let mut e = Msg::default();
        e.str(field::ENTRY_KEY, k).str(field::ENTRY_VALUE, v);
        model.msg(field::MODEL_METADATA_PROPS, &e);
    }
    model.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varints_are_protobuf_varints() {
        let mut m = Msg::default();
        m.varint(1);
        m.varint(300);
        m.varint(u64::MAX);
        assert_eq!(&m.0[..3], &[0x01, 0xac, 0x02]);
        assert_eq!(m.0.len(), 3 + 10);
        // A negative int64 is written as its two's complement in 10 bytes.
        let mut n = Msg::default();
        n.int(3, -1);
        assert_eq!(n.0, [0x18, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x01]);
    }

    fn tiny() -> PolicyGraph {
        PolicyGraph {
            obs_dim: 2,
            normalizer: Some((vec![0.0, 1.0], vec![1.0, 2.0], 5.0)),
            layers: vec![
                Layer {
                    weight: vec![1.0, 2.0, 9.0, 3.0, 4.0, 9.0],
                    out: 2,
                    inp: 3,
                    bias: vec![0.0, 0.0],
                    layer_norm: Some((vec![1.0, 1.0], vec![0.0, 0.0])),
                },
                Layer {
                    weight: vec![1.0, -1.0],
                    out: 1,
                    inp: 2,
                    bias: vec![0.5],
                    layer_norm: None,
                },
            ],
            layer_norm_eps: 1e-5,
            low: vec![-2.0],
            high: vec![2.0],
            metadata: BTreeMap::from([("env".to_owned(), "Tiny".to_owned())]),
        }
    }

    #[test]
    fn the_absorbing_column_is_left_out_and_names_are_in_the_model() {
        let bytes = model_bytes(&tiny(), OnnxDtype::Float64);
        let text = String::from_utf8_lossy(&bytes);
        for name in [
            "observation",
            "action",
            "Gemm",
            "LayerNormalization",
            "Tanh",
            "obs_std",
            "Tiny",
        ] {
            assert!(text.contains(name), "{name}");
        }
        // l0_weight is [2, 2]: the flag's 9.0s are gone.
        let w: Vec<u8> = [1.0f64, 2.0, 3.0, 4.0].iter().flat_map(|v| v.to_le_bytes()).collect();
        assert!(bytes.windows(w.len()).any(|win| win == w.as_slice()));
        let nine = 9.0f64.to_le_bytes();
        assert!(!bytes.windows(8).any(|win| win == nine));
        let f32_model = model_bytes(&tiny(), OnnxDtype::Float32);
        assert!(f32_model.len() < bytes.len());
    }
}
