//! A minimal ONNX (protobuf) writer for the convolutional graphs of the keypoint networks, so
//! that dkslam can make models with reproducible weights without Python. Only the messages and
//! fields these graphs need are written (ONNX IR 8, opset 13).

/// Protobuf wire types.
const VARINT: u64 = 0;
const LEN: u64 = 2;
const FIXED32: u64 = 5;

/// ONNX `TensorProto.DataType.FLOAT`.
pub const ONNX_FLOAT: i64 = 1;
/// The ONNX IR version written.
pub const IR_VERSION: i64 = 8;
/// The default-domain opset written.
pub const OPSET: i64 = 13;

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn key(out: &mut Vec<u8>, field: u64, wire: u64) {
    varint(out, (field << 3) | wire);
}

fn int_field(out: &mut Vec<u8>, field: u64, v: i64) {
    key(out, field, VARINT);
    varint(out, v as u64);
}

fn bytes_field(out: &mut Vec<u8>, field: u64, b: &[u8]) {
    key(out, field, LEN);
    varint(out, b.len() as u64);
    out.extend_from_slice(b);
}

fn str_field(out: &mut Vec<u8>, field: u64, s: &str) {
    bytes_field(out, field, s.as_bytes());
}

/// A node attribute.
#[derive(Clone, Debug, PartialEq)]
pub enum Attr {
    /// A list of integers (`kernel_shape`, `pads`, `strides`).
    Ints(&'static str, Vec<i64>),
    /// One integer.
    Int(&'static str, i64),
    /// One float (`epsilon`).
    Float(&'static str, f32),
}

impl Attr {
    fn encode(&self) -> Vec<u8> {
        let mut a = Vec::new();
        match self {
            Attr::Ints(name, v) => {
                str_field(&mut a, 1, name);
                for x in v {
                    int_field(&mut a, 8, *x);
                }
                int_field(&mut a, 20, 7);
            }
            Attr::Int(name, v) => {
                str_field(&mut a, 1, name);
                int_field(&mut a, 3, *v);
                int_field(&mut a, 20, 2);
            }
            Attr::Float(name, v) => {
                str_field(&mut a, 1, name);
                key(&mut a, 2, FIXED32);
                a.extend_from_slice(&v.to_le_bytes());
                int_field(&mut a, 20, 1);
            }
        }
        a
    }
}

/// A graph under construction.
#[derive(Clone, Debug, Default)]
pub struct Graph {
    nodes: Vec<Vec<u8>>,
    initializers: Vec<Vec<u8>>,
    inputs: Vec<Vec<u8>>,
    outputs: Vec<Vec<u8>>,
    parameters: usize,
}

/// A tensor dimension of a graph input or output.
#[derive(Clone, Debug, PartialEq)]
pub enum Dim {
    /// A fixed size.
    Fixed(i64),
    /// A named dynamic size.
    Dynamic(&'static str),
}

fn value_info(name: &str, dims: &[Dim]) -> Vec<u8> {
    let mut shape = Vec::new();
    for d in dims {
        let mut dim = Vec::new();
        match d {
            Dim::Fixed(v) => int_field(&mut dim, 1, *v),
            Dim::Dynamic(p) => str_field(&mut dim, 2, p),
        }
        bytes_field(&mut shape, 1, &dim);
    }
    let mut tensor = Vec::new();
    int_field(&mut tensor, 1, ONNX_FLOAT);
    bytes_field(&mut tensor, 2, &shape);
    let mut ty = Vec::new();
    bytes_field(&mut ty, 1, &tensor);
    let mut vi = Vec::new();
    str_field(&mut vi, 1, name);
    bytes_field(&mut vi, 2, &ty);
    vi
}

impl Graph {
    /// Declares a float graph input.
    pub fn input(&mut self, name: &str, dims: &[Dim]) {
        self.inputs.push(value_info(name, dims));
    }

    /// Declares a float graph output.
    pub fn output(&mut self, name: &str, dims: &[Dim]) {
        self.outputs.push(value_info(name, dims));
    }

    /// Adds a float initializer (weights), raw little-endian.
    pub fn initializer(&mut self, name: &str, dims: &[i64], values: &[f32]) {
        let mut t = Vec::new();
        for d in dims {
            int_field(&mut t, 1, *d);
        }
        int_field(&mut t, 2, ONNX_FLOAT);
        str_field(&mut t, 8, name);
        let raw: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        bytes_field(&mut t, 9, &raw);
        self.initializers.push(t);
        self.parameters += values.len();
    }

    /// Adds a node.
    pub fn node(
        &mut self,
        op: &str,
        name: &str,
        inputs: &[&str],
        outputs: &[&str],
        attrs: &[Attr],
    ) {
        let mut n = Vec::new();
        for i in inputs {
            str_field(&mut n, 1, i);
        }
        for o in outputs {
            str_field(&mut n, 2, o);
        }
        str_field(&mut n, 3, name);
        str_field(&mut n, 4, op);
        for a in attrs {
            bytes_field(&mut n, 5, &a.encode());
        }
        self.nodes.push(n);
    }

    /// Number of weights added so far.
    pub fn parameters(&self) -> usize {
        self.parameters
    }

    /// Serialises a `ModelProto` with this graph and `metadata` (ONNX `metadata_props`).
    pub fn to_model(&self, graph_name: &str, metadata: &[(String, String)]) -> Vec<u8> {
        let mut g = Vec::new();
        for n in &self.nodes {
            bytes_field(&mut g, 1, n);
        }
        str_field(&mut g, 2, graph_name);
        for t in &self.initializers {
            bytes_field(&mut g, 5, t);
        }
        for i in &self.inputs {
            bytes_field(&mut g, 11, i);
        }
        for o in &self.outputs {
            bytes_field(&mut g, 12, o);
        }
        let mut m = Vec::new();
        int_field(&mut m, 1, IR_VERSION);
        str_field(&mut m, 2, "dkslam");
        str_field(&mut m, 3, env!("CARGO_PKG_VERSION"));
        bytes_field(&mut m, 7, &g);
        let mut opset = Vec::new();
        str_field(&mut opset, 1, "");
        int_field(&mut opset, 2, OPSET);
        bytes_field(&mut m, 8, &opset);
        for (k, v) in metadata {
            let mut e = Vec::new();
            str_field(&mut e, 1, k);
            str_field(&mut e, 2, v);
            bytes_field(&mut m, 14, &e);
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varints_encode_as_protobuf() {
        let mut v = Vec::new();
        varint(&mut v, 1);
        varint(&mut v, 300);
        varint(&mut v, u64::MAX);
        assert_eq!(&v[..3], &[0x01, 0xAC, 0x02]);
        assert_eq!(v.len(), 3 + 10);
        let mut k = Vec::new();
        key(&mut k, 14, LEN);
        assert_eq!(k, vec![0x72]);
    }
}
