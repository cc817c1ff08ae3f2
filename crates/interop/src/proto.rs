//! Protobuf's wire format (proto3), write-only: enough to encode TensorBoard's `Event` and ONNX's
//! `ModelProto`. A field is a key (`field << 3 | wire type`) and a value; a nested message is
//! length-delimited bytes. Fields are written in the order the caller writes them (any order is
//! valid protobuf; readers take the last value of a singular field written twice).

/// A message being encoded.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Message {
    bytes: Vec<u8>,
}

/// Wire type 0: varint.
const VARINT: u64 = 0;
/// Wire type 1: 64-bit little-endian.
const FIXED64: u64 = 1;
/// Wire type 2: length-delimited.
const LEN: u64 = 2;
/// Wire type 5: 32-bit little-endian.
const FIXED32: u64 = 5;

impl Message {
    /// An empty message.
    pub fn new() -> Self {
        Self::default()
    }

    /// The encoded bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// The encoded bytes, owned.
    pub fn into_bytes(self) -> Vec<u8> {
        self.bytes
    }

    fn raw_varint(&mut self, mut v: u64) {
        while v >= 0x80 {
            self.bytes.push((v as u8) | 0x80);
            v >>= 7;
        }
        self.bytes.push(v as u8);
    }

    fn key(&mut self, field: u32, wire_type: u64) {
        self.raw_varint((u64::from(field) << 3) | wire_type);
    }

    /// An unsigned integer, `int32`, `int64` or `enum` field (negative `int64`s are their
    /// two's-complement `u64`, as protobuf encodes them).
    pub fn varint(&mut self, field: u32, v: u64) -> &mut Self {
        self.key(field, VARINT);
        self.raw_varint(v);
        self
    }

    /// An `int64` field.
    pub fn int64(&mut self, field: u32, v: i64) -> &mut Self {
        self.varint(field, v as u64)
    }

    /// A `double` field.
    pub fn double(&mut self, field: u32, v: f64) -> &mut Self {
        self.key(field, FIXED64);
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// A `float` field.
    pub fn float(&mut self, field: u32, v: f32) -> &mut Self {
        self.key(field, FIXED32);
        self.bytes.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// A `bytes` field.
    pub fn bytes_field(&mut self, field: u32, v: &[u8]) -> &mut Self {
        self.key(field, LEN);
        self.raw_varint(v.len() as u64);
        self.bytes.extend_from_slice(v);
        self
    }

    /// A `string` field.
    pub fn string(&mut self, field: u32, v: &str) -> &mut Self {
        self.bytes_field(field, v.as_bytes())
    }

    /// A nested message field.
    pub fn message(&mut self, field: u32, m: &Message) -> &mut Self {
        self.bytes_field(field, &m.bytes)
    }

    /// A packed `repeated float` field.
    pub fn packed_floats(&mut self, field: u32, v: &[f32]) -> &mut Self {
        self.key(field, LEN);
        self.raw_varint(4 * v.len() as u64);
        for x in v {
            self.bytes.extend_from_slice(&x.to_le_bytes());
        }
        self
    }

    /// A packed `repeated int64` field.
    pub fn packed_int64s(&mut self, field: u32, v: &[i64]) -> &mut Self {
        let mut body = Message::new();
        for &x in v {
            body.raw_varint(x as u64);
        }
        self.bytes_field(field, &body.bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // The examples of protobuf's encoding guide (protobuf.dev/programming-guides/encoding).
    #[test]
    fn the_encoding_guides_examples() {
        assert_eq!(Message::new().varint(1, 150).bytes(), [0x08, 0x96, 0x01]);
        assert_eq!(
            Message::new().string(2, "testing").bytes(),
            [0x12, 0x07, 0x74, 0x65, 0x73, 0x74, 0x69, 0x6e, 0x67]
        );
        let mut inner = Message::new();
        inner.varint(1, 150);
        assert_eq!(
            Message::new().message(3, &inner).bytes(),
            [0x1a, 0x03, 0x08, 0x96, 0x01]
        );
        assert_eq!(
            Message::new().packed_int64s(4, &[3, 270, 86942]).bytes(),
            [0x22, 0x06, 0x03, 0x8e, 0x02, 0x9e, 0xa7, 0x05]
        );
    }

    #[test]
    fn negative_integers_fixed_widths_and_large_fields() {
        // int64 -1: ten bytes, all ones.
        let mut m = Message::new();
        m.int64(1, -1);
        assert_eq!(
            m.bytes()[1..],
            [0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x01]
        );
        assert_eq!(
            Message::new().double(1, 1.0).bytes(),
            [0x09, 0, 0, 0, 0, 0, 0, 0xf0, 0x3f]
        );
        assert_eq!(
            Message::new().float(2, 1.0).bytes(),
            [0x15, 0, 0, 0x80, 0x3f]
        );
        assert_eq!(
            Message::new().packed_floats(5, &[1.0, -2.0]).bytes(),
            [0x2a, 8, 0, 0, 0x80, 0x3f, 0, 0, 0, 0xc0]
        );
        // Field 16 needs a two-byte key.
        assert_eq!(Message::new().varint(16, 1).bytes(), [0x80, 0x01, 0x01]);
    }
}
