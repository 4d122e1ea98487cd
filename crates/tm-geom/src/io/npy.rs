//! NumPy `.npy` arrays of shape `[n, 3]`, `f32` or `f64`, either byte order, C or Fortran order.
use std::path::Path;

use crate::error::IoError;
use crate::mesh::{Mesh, Point};

const MAGIC: &[u8] = b"\x93NUMPY";

/// The header of an `.npy` array: element type, byte order, layout, shape and where the data
/// starts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header {
    /// Bytes per element (4 or 8).
    pub size: usize,
    /// Big-endian elements.
    pub big_endian: bool,
    /// `float64` elements (else `float32`).
    pub is_f64: bool,
    /// Fortran (column-major) order.
    pub fortran: bool,
    /// The array's shape.
    pub shape: Vec<usize>,
    /// Byte offset of the data.
    pub data_offset: usize,
}

/// Reads and checks the header of an `.npy` file (float32 or float64 only).
///
/// # Errors
/// Bad magic, version or header text, another dtype.
pub fn header(bytes: &[u8], path: &Path) -> Result<Header, IoError> {
    let bad = |r: &str| IoError::invalid(path, r.to_string());
    if bytes.len() < 10 || &bytes[..6] != MAGIC {
        return Err(bad("not an .npy file (bad magic)"));
    }
    let (header_len, start): (usize, usize) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12),
        v => return Err(IoError::invalid(path, format!("unsupported .npy version {v}"))),
    };
    let header = bytes.get(start..start.saturating_add(header_len)).ok_or_else(|| bad("truncated header"))?;
    let header = std::str::from_utf8(header).map_err(|_| bad("header is not text"))?;
    let field = |key: &str| -> Option<&str> {
        let at = header.find(&format!("'{key}'"))? + key.len() + 2;
        let rest = header[at..].trim_start().strip_prefix(':')?.trim_start();
        Some(rest)
    };
    let descr = field("descr").ok_or_else(|| bad("header has no descr"))?;
    let descr = descr.trim_start_matches(['\'', '"']);
    let descr = &descr[..descr.find(['\'', '"']).ok_or_else(|| bad("bad descr"))?];
    let (size, big_endian, is_f64) = match descr {
        "<f4" | "|f4" | "=f4" => (4, false, false),
        ">f4" => (4, true, false),
        "<f8" | "|f8" | "=f8" => (8, false, true),
        ">f8" => (8, true, true),
        other => {
            let shown: String = other.chars().take(16).collect();
            return Err(IoError::invalid(path, format!("dtype {shown} is not supported (need float32 or float64)")));
        }
    };
    let fortran = field("fortran_order").ok_or_else(|| bad("header has no fortran_order"))?.starts_with("True");
    let shape = field("shape").ok_or_else(|| bad("header has no shape"))?;
    let shape = shape.strip_prefix('(').ok_or_else(|| bad("bad shape"))?;
    let shape = &shape[..shape.find(')').ok_or_else(|| bad("bad shape"))?];
    let shape: Vec<usize> = shape
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().map_err(|_| bad("bad shape")))
        .collect::<Result<_, _>>()?;
    Ok(Header { size, big_endian, is_f64, fortran, shape, data_offset: start + header_len })
}

/// Parses an `.npy` array in memory into a point cloud.
///
/// # Errors
/// Bad magic or header, a dtype other than f32/f64, a shape other than `[n, 3]`, truncation,
/// non-finite values.
pub fn parse(bytes: &[u8], path: &Path) -> Result<Mesh, IoError> {
    let Header { size, big_endian: big, is_f64, fortran, shape: dims, data_offset } = header(bytes, path)?;
    if dims.len() != 2 || dims[1] != 3 {
        return Err(IoError::invalid(path, format!("array shape {dims:?} is not [n, 3]")));
    }
    let n = dims[0];
    let data = &bytes[data_offset..];
    if n.checked_mul(3 * size).is_none_or(|need| data.len() < need) {
        return Err(IoError::invalid(
            path,
            format!("truncated: shape [{n}, 3] needs {} bytes, {} present", n.saturating_mul(3 * size), data.len()),
        ));
    }
    let value = |k: usize| -> f64 {
        let b = &data[k * size..(k + 1) * size];
        if is_f64 {
            let a: [u8; 8] = b.try_into().expect("8-byte slice");
            if big {
                f64::from_be_bytes(a)
            } else {
                f64::from_le_bytes(a)
            }
        } else {
            let a: [u8; 4] = b.try_into().expect("4-byte slice");
            (if big { f32::from_be_bytes(a) } else { f32::from_le_bytes(a) }) as f64
        }
    };
    let positions: Vec<[f64; 3]> = (0..n)
        .map(|i| if fortran { [value(i), value(n + i), value(2 * n + i)] } else { [value(3 * i), value(3 * i + 1), value(3 * i + 2)] })
        .collect();
    if let Some(index) = positions.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(IoError::invalid(path, format!("point {index} has a NaN or infinite coordinate")));
    }
    let mesh = Mesh::from_positions(&positions);
    if let Err(crate::GeomError::NonFinite { index }) = crate::mesh::check_finite(&mesh.points) {
        return Err(IoError::invalid(path, format!("point {index} is beyond the range of 32-bit floats")));
    }
    Ok(mesh)
}

/// Encodes points as a `<f4` `[n, 3]` C-order array (format version 1.0).
pub fn encode(points: &[Point]) -> Vec<u8> {
    encode_f32(&points.iter().flatten().copied().collect::<Vec<_>>(), &[points.len(), 3])
}

/// Encodes a mesh's points: `<f4` as [`encode`], or `<f8` positions (origin + point) for a mesh
/// with an [`Mesh::origin`].
pub fn encode_mesh(mesh: &Mesh) -> Vec<u8> {
    if !mesh.has_origin() {
        return encode(&mesh.points);
    }
    let values: Vec<u8> = (0..mesh.points.len()).flat_map(|i| mesh.position(i)).flat_map(f64::to_le_bytes).collect();
    with_header("<f8", &[mesh.points.len(), 3], &values)
}

/// Encodes any `f32` array of the given shape (C order).
pub fn encode_f32(values: &[f32], shape: &[usize]) -> Vec<u8> {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    with_header("<f4", shape, &bytes)
}

/// A format-1.0 file: the header for `descr` and `shape` (C order), padded to 64 bytes, then
/// the little-endian values.
fn with_header(descr: &str, shape: &[usize], values: &[u8]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape = if dims.len() == 1 { format!("({},)", dims[0]) } else { format!("({})", dims.join(", ")) };
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    let total = MAGIC.len() + 4 + header.len() + 1;
    header.push_str(&" ".repeat((64 - total % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + values.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(values);
    out
}
