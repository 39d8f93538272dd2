//! Flow fields as NumPy `.npy` files (the paper's `flow/<id>_flow.npy`):
//! format version 1.0, dtype `'<f4'`, shape `(H, W, 2)` in C order, i.e.
//! `a[row, col] = [u, v]` px — what `np.save(path, flow)` writes for an
//! OpenCV flow.
//!
//! Layout (NumPy's format specification, NEP 1): the magic `\x93NUMPY`, the
//! version bytes `1, 0`, the header length as u16 little-endian, then the
//! header — an ASCII Python dict literal
//! `{'descr': '<f4', 'fortran_order': False, 'shape': (H, W, 2), }` padded
//! with spaces and ended by `\n` so that the data start at a multiple of
//! 64 bytes — then the H·W·2 little-endian f32 values.

use std::path::Path;

use super::FlowField;
use crate::{Error, Result};

/// The 6-byte magic string of every .npy file.
pub const MAGIC: &[u8; 6] = b"\x93NUMPY";
/// Data start at a multiple of this many bytes.
const ALIGN: usize = 64;

/// The complete file contents of `flow` as a version 1.0 `.npy`.
pub fn encode_flow_npy(flow: &FlowField) -> Result<Vec<u8>> {
    let n = flow
        .width
        .checked_mul(flow.height)
        .filter(|&n| n == flow.uv.len())
        .ok_or_else(|| {
            Error::param(
                "flow field",
                format!(
                    "{} vectors for a {}x{} grid",
                    flow.uv.len(),
                    flow.width,
                    flow.height
                ),
            )
        })?;
    let dict = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, {}, 2), }}",
        flow.height, flow.width
    );
    // 10 bytes of magic, version and length, the dict, padding, '\n'.
    let total = (10 + dict.len() + 1).div_ceil(ALIGN) * ALIGN;
    let header_len = total - 10;
    let header_len_u16 = u16::try_from(header_len)
        .map_err(|_| Error::param("flow field", "shape too long for a version 1.0 header"))?;
    let mut out = Vec::with_capacity(total + n * 8);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&header_len_u16.to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out.resize(total - 1, b' ');
    out.push(b'\n');
    for [u, v] in &flow.uv {
        out.extend_from_slice(&u.to_le_bytes());
        out.extend_from_slice(&v.to_le_bytes());
    }
    Ok(out)
}

/// Write `flow` to `path` as a version 1.0 `.npy` (`'<f4'`, shape (H, W, 2)),
/// atomically (temporary file, then rename).
pub fn write_flow_npy(path: &Path, flow: &FlowField) -> Result<()> {
    let bytes = encode_flow_npy(flow)?;
    crate::io::write_bytes_atomic(path, &bytes)
}

/// Read a flow field written by [`write_flow_npy`] or by
/// `np.save(path, flow.astype('<f4'))` for a C-order (H, W, 2) array
/// (format versions 1.0, 2.0 and 3.0). Strict: the error names the file and
/// the problem for a bad magic string or version, a malformed header, a
/// dtype other than `'<f4'`, Fortran order, a shape other than (H, W, 2),
/// and a data section that is shorter or longer than the shape says.
/// Values are returned as stored (NaN included).
pub fn read_flow_npy(path: &Path) -> Result<FlowField> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    decode_flow_npy(path, &bytes)
}

/// [`read_flow_npy`] on bytes already in memory (`path` names them in errors).
pub fn decode_flow_npy(path: &Path, bytes: &[u8]) -> Result<FlowField> {
    if bytes.len() < 8 || &bytes[..6] != MAGIC {
        return Err(Error::decode(
            path,
            "not a NumPy .npy file (bad magic string)",
        ));
    }
    let (major, minor) = (bytes[6], bytes[7]);
    let (len_size, ascii) = match (major, minor) {
        (1, 0) => (2, true),
        (2, 0) => (4, true),
        (3, 0) => (4, false),
        _ => {
            return Err(Error::decode(
                path,
                format!("unsupported .npy format version {major}.{minor}"),
            ));
        }
    };
    let start = 8 + len_size;
    if bytes.len() < start {
        return Err(Error::decode_at(
            path,
            "header",
            "truncated before the header length",
        ));
    }
    let header_len = if len_size == 2 {
        usize::from(u16::from_le_bytes([bytes[8], bytes[9]]))
    } else {
        u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize
    };
    let data_start = start
        .checked_add(header_len)
        .filter(|&e| e <= bytes.len())
        .ok_or_else(|| {
            Error::decode_at(
                path,
                "header",
                format!(
                    "truncated: header of {header_len} bytes, file of {} bytes",
                    bytes.len()
                ),
            )
        })?;
    let raw = &bytes[start..data_start];
    if ascii && !raw.is_ascii() {
        return Err(Error::decode_at(
            path,
            "header",
            "non-ASCII bytes in a version 1/2 header",
        ));
    }
    let text =
        std::str::from_utf8(raw).map_err(|_| Error::decode_at(path, "header", "not UTF-8"))?;
    let header = parse_header(text).map_err(|m| Error::decode_at(path, "header", m))?;
    if header.descr != "<f4" {
        return Err(Error::decode_at(
            path,
            "header descr",
            format!(
                "dtype '{}', expected '<f4' (little-endian float32)",
                header.descr
            ),
        ));
    }
    if header.fortran_order {
        return Err(Error::decode_at(
            path,
            "header fortran_order",
            "Fortran-ordered array, expected C order",
        ));
    }
    let (h, w) = match header.shape[..] {
        [h, w, 2] if h > 0 && w > 0 => (h, w),
        _ => {
            return Err(Error::decode_at(
                path,
                "header shape",
                format!("shape {:?}, expected (H, W, 2) with H, W ≥ 1", header.shape),
            ));
        }
    };
    let n = h
        .checked_mul(w)
        .filter(|n| n.checked_mul(8).is_some())
        .ok_or_else(|| {
            Error::decode_at(
                path,
                "header shape",
                format!("shape ({h}, {w}, 2) is too large"),
            )
        })?;
    let data = &bytes[data_start..];
    if data.len() != n * 8 {
        let what = if data.len() < n * 8 {
            "truncated"
        } else {
            "trailing bytes"
        };
        return Err(Error::decode(
            path,
            format!(
                "{what}: {} data bytes, shape ({h}, {w}, 2) needs {}",
                data.len(),
                n * 8
            ),
        ));
    }
    let f = |c: &[u8]| f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
    let uv = data
        .chunks_exact(8)
        .map(|c| [f(&c[..4]), f(&c[4..])])
        .collect();
    Ok(FlowField {
        width: w,
        height: h,
        uv,
    })
}

/// The three entries of a .npy header dict.
#[derive(Debug)]
struct Header {
    descr: String,
    fortran_order: bool,
    shape: Vec<usize>,
}

enum Value {
    Str(String),
    Bool(bool),
    Tuple(Vec<usize>),
}

/// Parse the Python dict literal of a .npy header: exactly the keys
/// 'descr' (a string), 'fortran_order' (True/False) and 'shape' (a tuple of
/// non-negative integers), each once.
fn parse_header(text: &str) -> std::result::Result<Header, String> {
    let mut p = Parser {
        s: text.as_bytes(),
        i: 0,
    };
    p.ws();
    p.expect(b'{')?;
    let (mut descr, mut fortran, mut shape) = (None, None, None);
    loop {
        p.ws();
        if p.eat(b'}') {
            break;
        }
        let key = p.string()?;
        p.ws();
        p.expect(b':')?;
        p.ws();
        let value = p.value()?;
        let dup = match (key.as_str(), value) {
            ("descr", Value::Str(s)) => descr.replace(s).is_some(),
            ("fortran_order", Value::Bool(b)) => fortran.replace(b).is_some(),
            ("shape", Value::Tuple(t)) => shape.replace(t).is_some(),
            ("descr" | "fortran_order" | "shape", _) => {
                return Err(format!("'{key}' has the wrong type"));
            }
            _ => return Err(format!("unexpected key '{key}'")),
        };
        if dup {
            return Err(format!("key '{key}' given twice"));
        }
        p.ws();
        if p.eat(b',') {
            continue;
        }
        p.ws();
        p.expect(b'}')?;
        break;
    }
    if p.s[p.i..].iter().any(|c| !c.is_ascii_whitespace()) {
        return Err("text after the dict".into());
    }
    Ok(Header {
        descr: descr.ok_or("missing 'descr'")?,
        fortran_order: fortran.ok_or("missing 'fortran_order'")?,
        shape: shape.ok_or("missing 'shape'")?,
    })
}

struct Parser<'a> {
    s: &'a [u8],
    i: usize,
}

impl Parser<'_> {
    fn ws(&mut self) {
        while self.i < self.s.len() && self.s[self.i].is_ascii_whitespace() {
            self.i += 1;
        }
    }

    fn eat(&mut self, c: u8) -> bool {
        if self.s.get(self.i) == Some(&c) {
            self.i += 1;
            true
        } else {
            false
        }
    }

    fn expect(&mut self, c: u8) -> std::result::Result<(), String> {
        if self.eat(c) {
            Ok(())
        } else {
            Err(format!("expected '{}' at byte {}", c as char, self.i))
        }
    }

    fn string(&mut self) -> std::result::Result<String, String> {
        let q = match self.s.get(self.i) {
            Some(&q) if q == b'\'' || q == b'"' => q,
            _ => return Err(format!("expected a quoted string at byte {}", self.i)),
        };
        let begin = self.i + 1;
        let len = self.s[begin..]
            .iter()
            .position(|&c| c == q)
            .ok_or_else(|| format!("unterminated string at byte {}", self.i))?;
        self.i = begin + len + 1;
        String::from_utf8(self.s[begin..begin + len].to_vec())
            .map_err(|_| "string is not UTF-8".to_string())
    }

    fn value(&mut self) -> std::result::Result<Value, String> {
        let rest = &self.s[self.i..];
        if rest.starts_with(b"True") {
            self.i += 4;
            Ok(Value::Bool(true))
        } else if rest.starts_with(b"False") {
            self.i += 5;
            Ok(Value::Bool(false))
        } else if self.eat(b'(') {
            let mut t = Vec::new();
            loop {
                self.ws();
                if self.eat(b')') {
                    break;
                }
                let begin = self.i;
                while self.i < self.s.len() && self.s[self.i].is_ascii_digit() {
                    self.i += 1;
                }
                let digits = std::str::from_utf8(&self.s[begin..self.i]).unwrap_or("");
                let v: usize = digits
                    .parse()
                    .map_err(|_| format!("expected a non-negative integer at byte {begin}"))?;
                t.push(v);
                self.ws();
                if self.eat(b',') {
                    continue;
                }
                self.expect(b')')?;
                break;
            }
            Ok(Value::Tuple(t))
        } else {
            self.string().map(Value::Str)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> FlowField {
        FlowField {
            width: 3,
            height: 2,
            uv: (0..6)
                .map(|i| [i as f32 * 0.5, -(i as f32) - 0.25])
                .collect(),
        }
    }

    #[test]
    fn header_bytes_follow_the_spec() {
        let b = encode_flow_npy(&sample()).unwrap();
        assert_eq!(&b[..8], b"\x93NUMPY\x01\x00");
        let hl = usize::from(u16::from_le_bytes([b[8], b[9]]));
        assert_eq!((10 + hl) % 64, 0, "data must start 64-byte aligned");
        let header = std::str::from_utf8(&b[10..10 + hl]).unwrap();
        assert!(
            header.starts_with("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3, 2), }")
        );
        assert!(header.ends_with('\n'));
        assert!(header[..hl - 1].trim_end_matches(' ').ends_with('}'));
        assert_eq!(b.len(), 10 + hl + 6 * 8);
        // First vector [0.0, -0.25], second [0.5, -1.25], little-endian.
        assert_eq!(&b[10 + hl..10 + hl + 8], &[0, 0, 0, 0, 0, 0, 0x80, 0xbe]);
        assert_eq!(&b[10 + hl + 8..10 + hl + 12], &0.5f32.to_le_bytes());
    }

    #[test]
    fn round_trip_through_a_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/f_flow.npy");
        let f = sample();
        write_flow_npy(&path, &f).unwrap();
        assert_eq!(read_flow_npy(&path).unwrap(), f);
        // No temporary file left next to it.
        assert_eq!(
            std::fs::read_dir(path.parent().unwrap()).unwrap().count(),
            1
        );
    }

    /// NumPy itself reads the file (when `$ISSGEO_PYTHON`, default
    /// `python3`, has numpy; otherwise the byte-level test above is the
    /// check) and writes one that we read back.
    #[test]
    fn numpy_reads_and_writes_the_same_format() {
        let python = std::env::var("ISSGEO_PYTHON").unwrap_or_else(|_| "python3".into());
        let ok = std::process::Command::new(&python)
            .args(["-c", "import numpy"])
            .output()
            .map(|o| o.status.success())
            .unwrap_or(false);
        if !ok {
            eprintln!("numpy_reads_and_writes_the_same_format: {python} has no numpy, skipped");
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let ours = dir.path().join("ours.npy");
        let theirs = dir.path().join("theirs.npy");
        write_flow_npy(&ours, &sample()).unwrap();
        let script = format!(
            "import numpy as np\n\
             a = np.load({ours:?})\n\
             assert a.dtype == np.dtype('<f4') and a.shape == (2, 3, 2), (a.dtype, a.shape)\n\
             assert a[1, 2, 0] == 2.5 and a[1, 2, 1] == -5.25, a\n\
             np.save({theirs:?}, a * 2)\n",
            ours = ours.display().to_string(),
            theirs = theirs.display().to_string()
        );
        let out = std::process::Command::new(&python)
            .args(["-c", &script])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let back = read_flow_npy(&theirs).unwrap();
        let want: Vec<[f32; 2]> = sample()
            .uv
            .iter()
            .map(|[u, v]| [2.0 * u, 2.0 * v])
            .collect();
        assert_eq!((back.width, back.height), (3, 2));
        assert_eq!(back.uv, want);
    }

    fn with_header(dict: &str, data_bytes: usize) -> Vec<u8> {
        let mut b = MAGIC.to_vec();
        b.extend_from_slice(&[1, 0]);
        let mut h = dict.to_string();
        while (10 + h.len() + 1) % 64 != 0 {
            h.push(' ');
        }
        h.push('\n');
        b.extend_from_slice(&(h.len() as u16).to_le_bytes());
        b.extend_from_slice(h.as_bytes());
        b.resize(b.len() + data_bytes, 0);
        b
    }

    fn err(bytes: &[u8]) -> String {
        decode_flow_npy(Path::new("x_flow.npy"), bytes)
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn every_malformation_is_named_with_the_file() {
        let good = "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3, 2), }";
        assert!(decode_flow_npy(Path::new("x"), &with_header(good, 48)).is_ok());
        let cases: Vec<(Vec<u8>, &str)> = vec![
            (b"PK\x03\x04 not npy".to_vec(), "bad magic"),
            (
                {
                    let mut b = with_header(good, 48);
                    b[6] = 9;
                    b
                },
                "version 9.0",
            ),
            (
                with_header(good, 48)[..9].to_vec(),
                "truncated before the header length",
            ),
            (with_header(good, 48)[..40].to_vec(), "truncated: header"),
            (
                with_header(
                    "{'descr': '<f4', 'fortran_order': False 'shape': (2, 3, 2)}",
                    48,
                ),
                "expected '}'",
            ),
            (
                with_header(
                    "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3, 2), 'x': 'y'}",
                    48,
                ),
                "unexpected key 'x'",
            ),
            (
                with_header("{'descr': '<f4', 'shape': (2, 3, 2)}", 48),
                "missing 'fortran_order'",
            ),
            (
                with_header(
                    "{'descr': '<f4', 'descr': '<f4', 'fortran_order': False, 'shape': (2, 3, 2)}",
                    48,
                ),
                "given twice",
            ),
            (
                with_header(
                    "{'descr': '<f8', 'fortran_order': False, 'shape': (2, 3, 2), }",
                    96,
                ),
                "dtype '<f8'",
            ),
            (
                with_header(
                    "{'descr': '>f4', 'fortran_order': False, 'shape': (2, 3, 2), }",
                    48,
                ),
                "dtype '>f4'",
            ),
            (
                with_header(
                    "{'descr': '<f4', 'fortran_order': True, 'shape': (2, 3, 2), }",
                    48,
                ),
                "Fortran",
            ),
            (
                with_header(
                    "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }",
                    24,
                ),
                "shape [2, 3]",
            ),
            (
                with_header(
                    "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3, 3), }",
                    72,
                ),
                "shape [2, 3, 3]",
            ),
            (
                with_header(
                    "{'descr': '<f4', 'fortran_order': False, 'shape': (0, 3, 2), }",
                    0,
                ),
                "shape [0, 3, 2]",
            ),
            (
                with_header(
                    "{'descr': '<f4', 'fortran_order': False, 'shape': (2, -3, 2), }",
                    48,
                ),
                "non-negative integer",
            ),
            (with_header(good, 47), "truncated: 47 data bytes"),
            (with_header(good, 52), "trailing bytes: 52 data bytes"),
            (
                with_header(
                    "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3, 2), } x",
                    48,
                ),
                "text after the dict",
            ),
        ];
        for (bytes, want) in cases {
            let e = err(&bytes);
            assert!(
                e.contains("x_flow.npy") && e.contains(want),
                "{e:?} should contain {want:?}"
            );
        }
    }
}
