//! Stanford PLY: ascii and binary (both byte orders).
//!
//! Reads the `vertex` element's `x y z`, optional `nx ny nz`, colours (`red green blue` or
//! `r g b`, uchar or float) and texture coordinates (`u v`, `s t`, `texture_u texture_v`), and
//! the `face` element's index list (`vertex_indices` or `vertex_index`), polygons fan
//! triangulated. Other elements and properties are skipped. Header counts are checked against
//! the bytes present before anything is allocated.
use std::path::Path;

use super::text::{push_f32, push_polygon};
use crate::error::IoError;
use crate::mesh::Mesh;

/// PLY body encodings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    /// Text.
    Ascii,
    /// Binary, little endian.
    BinaryLittleEndian,
    /// Binary, big endian.
    BinaryBigEndian,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &str) -> Option<Scalar> {
        Some(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }
    fn is_float(self) -> bool {
        matches!(self, Scalar::F32 | Scalar::F64)
    }
    /// Reads one value at `b[..size]`.
    #[inline]
    fn read(self, b: &[u8], big: bool) -> f64 {
        macro_rules! rd {
            ($t:ty, $n:expr) => {{
                let a: [u8; $n] = b[..$n].try_into().expect("slice length checked by caller");
                (if big { <$t>::from_be_bytes(a) } else { <$t>::from_le_bytes(a) }) as f64
            }};
        }
        match self {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => rd!(i16, 2),
            Scalar::U16 => rd!(u16, 2),
            Scalar::I32 => rd!(i32, 4),
            Scalar::U32 => rd!(u32, 4),
            Scalar::F32 => rd!(f32, 4),
            Scalar::F64 => rd!(f64, 8),
        }
    }
}

#[derive(Debug, Clone)]
enum Property {
    Scalar { name: String, ty: Scalar },
    List { name: String, count: Scalar, item: Scalar },
}

#[derive(Debug, Clone)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

/// Where each wanted vertex attribute lives in the property list.
#[derive(Default)]
struct VertexLayout {
    xyz: [Option<usize>; 3],
    normal: [Option<usize>; 3],
    color: [Option<usize>; 3],
    uv: [Option<usize>; 2],
}

impl VertexLayout {
    fn new(el: &Element) -> Self {
        let mut l = VertexLayout::default();
        for (i, p) in el.properties.iter().enumerate() {
            let Property::Scalar { name, .. } = p else { continue };
            let slot = match name.as_str() {
                "x" => &mut l.xyz[0],
                "y" => &mut l.xyz[1],
                "z" => &mut l.xyz[2],
                "nx" => &mut l.normal[0],
                "ny" => &mut l.normal[1],
                "nz" => &mut l.normal[2],
                "red" | "r" | "diffuse_red" => &mut l.color[0],
                "green" | "g" | "diffuse_green" => &mut l.color[1],
                "blue" | "b" | "diffuse_blue" => &mut l.color[2],
                "u" | "s" | "texture_u" => &mut l.uv[0],
                "v" | "t" | "texture_v" => &mut l.uv[1],
                _ => continue,
            };
            *slot = Some(i);
        }
        l
    }
}

struct Header {
    encoding: Encoding,
    elements: Vec<Element>,
    /// Byte offset of the body.
    body: usize,
    /// Line number (1-based) of the first body line, for ascii errors.
    body_line: usize,
}

fn parse_header(bytes: &[u8], path: &Path) -> Result<Header, IoError> {
    let mut pos = 0;
    let mut line_no = 0;
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        let rest = &bytes[pos..];
        let Some(end) = memchr::memchr(b'\n', rest) else {
            return Err(IoError::parse(path, line_no + 1, "header ends before end_header"));
        };
        line_no += 1;
        let line = std::str::from_utf8(&rest[..end]).map_err(|_| IoError::parse(path, line_no, "header is not text"))?.trim();
        pos += end + 1;
        let mut tok = line.split_whitespace();
        let key = tok.next().unwrap_or("");
        if line_no == 1 {
            if key != "ply" {
                return Err(IoError::parse(path, 1, "not a PLY file (first line is not \"ply\")"));
            }
            continue;
        }
        match key {
            "" | "comment" | "obj_info" => {}
            "format" => {
                encoding = Some(match tok.next() {
                    Some("ascii") => Encoding::Ascii,
                    Some("binary_little_endian") => Encoding::BinaryLittleEndian,
                    Some("binary_big_endian") => Encoding::BinaryBigEndian,
                    other => {
                        return Err(IoError::parse(
                            path,
                            line_no,
                            format!("unknown format {}", other.map_or("(none)".into(), crate::error::quote)),
                        ))
                    }
                });
            }
            "element" => {
                let name = tok.next().ok_or_else(|| IoError::parse(path, line_no, "element without name"))?;
                let count: usize = tok
                    .next()
                    .and_then(|c| c.parse().ok())
                    .ok_or_else(|| IoError::parse(path, line_no, "element count is not a number"))?;
                elements.push(Element { name: name.to_string(), count, properties: Vec::new() });
            }
            "property" => {
                let el = elements.last_mut().ok_or_else(|| IoError::parse(path, line_no, "property before any element"))?;
                let bad = || IoError::parse(path, line_no, format!("bad property line {}", crate::error::quote(line)));
                let t = tok.next().ok_or_else(bad)?;
                let prop = if t == "list" {
                    let count = tok.next().and_then(Scalar::parse).ok_or_else(bad)?;
                    let item = tok.next().and_then(Scalar::parse).ok_or_else(bad)?;
                    if count.is_float() {
                        return Err(bad());
                    }
                    Property::List { name: tok.next().ok_or_else(bad)?.to_string(), count, item }
                } else {
                    let ty = Scalar::parse(t).ok_or_else(bad)?;
                    Property::Scalar { name: tok.next().ok_or_else(bad)?.to_string(), ty }
                };
                el.properties.push(prop);
            }
            "end_header" => break,
            other => return Err(IoError::parse(path, line_no, format!("unexpected header keyword {}", crate::error::quote(other)))),
        }
    }
    let encoding = encoding.ok_or_else(|| IoError::parse(path, line_no, "header has no format line"))?;
    Ok(Header { encoding, elements, body: pos, body_line: line_no + 1 })
}

/// Decoded face list and vertex attributes, filled element by element.
#[derive(Default)]
struct Sink {
    mesh: Mesh,
    /// Vertex positions as read (f64), placed into `mesh` at the end.
    positions: Vec<[f64; 3]>,
    n_vertices: usize,
}

impl Sink {
    fn begin_vertices(&mut self, el: &Element, layout: &VertexLayout, capacity: usize) {
        self.n_vertices = el.count;
        self.positions = Vec::with_capacity(capacity);
        if layout.normal.iter().all(Option::is_some) {
            self.mesh.normals = Some(Vec::with_capacity(capacity));
        }
        if layout.color.iter().all(Option::is_some) {
            self.mesh.colors = Some(Vec::with_capacity(capacity));
        }
        if layout.uv.iter().all(Option::is_some) {
            self.mesh.uvs = Some(Vec::with_capacity(capacity));
        }
    }

    /// The mesh, its points placed from the positions read ([`Mesh::from_positions`]).
    fn finish(mut self) -> Mesh {
        let placed = Mesh::from_positions(&self.positions);
        (self.mesh.points, self.mesh.origin) = (placed.points, placed.origin);
        self.mesh
    }

    /// Appends one vertex from its decoded property values.
    fn push_vertex(&mut self, values: &[f64], el: &Element, layout: &VertexLayout) -> Result<(), String> {
        let get = |i: Option<usize>| values[i.expect("layout checked")];
        let p = [get(layout.xyz[0]), get(layout.xyz[1]), get(layout.xyz[2])];
        if !p.iter().all(|c| c.is_finite()) {
            return Err("coordinate is NaN or infinite".into());
        }
        self.positions.push(p);
        if let Some(n) = self.mesh.normals.as_mut() {
            n.push([get(layout.normal[0]) as f32, get(layout.normal[1]) as f32, get(layout.normal[2]) as f32]);
        }
        if let Some(c) = self.mesh.colors.as_mut() {
            let float = matches!(&el.properties[layout.color[0].expect("checked")], Property::Scalar { ty, .. } if ty.is_float());
            let ch = |i| {
                let v = get(layout.color[i]);
                (if float { v * 255.0 } else { v }).round().clamp(0.0, 255.0) as u8
            };
            c.push([ch(0), ch(1), ch(2)]);
        }
        if let Some(t) = self.mesh.uvs.as_mut() {
            t.push([get(layout.uv[0]) as f32, get(layout.uv[1]) as f32]);
        }
        Ok(())
    }
}

/// Parses a PLY file in memory.
///
/// # Errors
/// Malformed header or body, truncation, out-of-range face indices, non-finite coordinates.
pub fn parse(bytes: &[u8], path: &Path) -> Result<Mesh, IoError> {
    let header = parse_header(bytes, path)?;
    let vertex_el = header.elements.iter().position(|e| e.name == "vertex").ok_or_else(|| IoError::invalid(path, "no vertex element"))?;
    let layout = VertexLayout::new(&header.elements[vertex_el]);
    if layout.xyz.iter().any(Option::is_none) {
        return Err(IoError::invalid(path, "vertex element lacks x, y or z"));
    }
    if let Some(face) = header.elements.iter().position(|e| e.name == "face") {
        if face < vertex_el {
            return Err(IoError::invalid(path, "face element comes before vertex element"));
        }
    }
    match header.encoding {
        Encoding::Ascii => parse_ascii(bytes, &header, &layout, path),
        Encoding::BinaryLittleEndian => parse_binary(bytes, &header, &layout, false, path),
        Encoding::BinaryBigEndian => parse_binary(bytes, &header, &layout, true, path),
    }
}

fn face_list_index(el: &Element) -> Option<usize> {
    el.properties.iter().position(|p| matches!(p, Property::List { name, .. } if name == "vertex_indices" || name == "vertex_index"))
}

fn parse_binary(bytes: &[u8], h: &Header, layout: &VertexLayout, big: bool, path: &Path) -> Result<Mesh, IoError> {
    let mut pos = h.body;
    let mut sink = Sink::default();
    let mut values = Vec::new();
    let mut polygon = Vec::new();
    for el in &h.elements {
        let fixed: Option<usize> = el
            .properties
            .iter()
            .map(|p| match p {
                Property::Scalar { ty, .. } => Some(ty.size()),
                Property::List { .. } => None,
            })
            .sum();
        // Minimum bytes per record: each list has at least its count field.
        let min_record: usize = el
            .properties
            .iter()
            .map(|p| match p {
                Property::Scalar { ty, .. } => ty.size(),
                Property::List { count, .. } => count.size(),
            })
            .sum();
        let remaining = bytes.len() - pos;
        if min_record > 0 && el.count > remaining / min_record {
            return Err(IoError::invalid(
                path,
                format!(
                    "truncated: header declares {} {} records (at least {} bytes each) but only {} bytes follow",
                    el.count, el.name, min_record, remaining
                ),
            ));
        }
        if el.properties.is_empty() {
            continue;
        }
        let is_vertex = el.name == "vertex";
        let face_list = if el.name == "face" { face_list_index(el) } else { None };
        if is_vertex {
            sink.begin_vertices(el, layout, el.count);
        }
        if let (Some(size), true) = (fixed, is_vertex) {
            // Fast path: fixed-size vertex records.
            let offsets: Vec<(usize, Scalar)> = el
                .properties
                .iter()
                .scan(0, |off, p| {
                    let Property::Scalar { ty, .. } = p else { unreachable!("fixed record has no list") };
                    let o = *off;
                    *off += ty.size();
                    Some((o, *ty))
                })
                .collect();
            values.resize(offsets.len(), 0.0);
            for i in 0..el.count {
                let rec = &bytes[pos + i * size..pos + (i + 1) * size];
                for (v, &(o, ty)) in values.iter_mut().zip(&offsets) {
                    *v = ty.read(&rec[o..], big);
                }
                sink.push_vertex(&values, el, layout).map_err(|r| IoError::invalid(path, format!("vertex {i}: {r}")))?;
            }
            pos += el.count * size;
            continue;
        }
        for i in 0..el.count {
            values.clear();
            for (pi, p) in el.properties.iter().enumerate() {
                match p {
                    Property::Scalar { ty, .. } => {
                        let b = bytes.get(pos..pos + ty.size()).ok_or_else(|| truncated(path, el, i))?;
                        values.push(ty.read(b, big));
                        pos += ty.size();
                    }
                    Property::List { count, item, .. } => {
                        let b = bytes.get(pos..pos + count.size()).ok_or_else(|| truncated(path, el, i))?;
                        let n = count.read(b, big);
                        pos += count.size();
                        if !(0.0..=1e9).contains(&n) {
                            return Err(IoError::invalid(path, format!("{} {i}: bad list length {n}", el.name)));
                        }
                        let n = n as usize;
                        let len = n * item.size();
                        let b = bytes.get(pos..pos + len).ok_or_else(|| truncated(path, el, i))?;
                        if face_list == Some(pi) {
                            polygon.clear();
                            for k in 0..n {
                                let v = item.read(&b[k * item.size()..], big);
                                if !(0.0..=u32::MAX as f64).contains(&v) || v.fract() != 0.0 {
                                    return Err(IoError::invalid(path, format!("face {i}: bad vertex index {v}")));
                                }
                                polygon.push(v as u32);
                            }
                            push_polygon(&mut sink.mesh.faces, &polygon, sink.n_vertices, path, 0)
                                .map_err(|e| reline(e, path, &format!("face {i}")))?;
                        }
                        pos += len;
                        values.push(f64::NAN);
                    }
                }
            }
            if is_vertex {
                sink.push_vertex(&values, el, layout).map_err(|r| IoError::invalid(path, format!("vertex {i}: {r}")))?;
            }
        }
    }
    Ok(sink.finish())
}

fn truncated(path: &Path, el: &Element, i: usize) -> IoError {
    IoError::invalid(path, format!("truncated: file ends inside {} {i} of {}", el.name, el.count))
}

/// Binary bodies have no lines: turn a line-0 parse error into a record-named one.
fn reline(e: IoError, path: &Path, what: &str) -> IoError {
    match e {
        IoError::Parse { reason, .. } => IoError::invalid(path, format!("{what}: {reason}")),
        other => other,
    }
}

fn parse_ascii(bytes: &[u8], h: &Header, layout: &VertexLayout, path: &Path) -> Result<Mesh, IoError> {
    let body = std::str::from_utf8(&bytes[h.body..]).map_err(|_| IoError::invalid(path, "ascii body is not text"))?;
    let mut lines = body.lines().enumerate().map(|(i, l)| (h.body_line + i, l)).filter(|(_, l)| !l.trim().is_empty());
    let mut sink = Sink::default();
    let mut values = Vec::new();
    let mut polygon = Vec::new();
    // An ascii record takes at least two bytes ("0\n"): a cheap bound on the header's counts.
    let cap_bound = body.len() / 2 + 1;
    for el in &h.elements {
        if el.properties.is_empty() {
            continue;
        }
        let is_vertex = el.name == "vertex";
        let face_list = if el.name == "face" { face_list_index(el) } else { None };
        if el.count > cap_bound {
            return Err(IoError::invalid(
                path,
                format!("truncated: header declares {} {} records but the body is only {} bytes", el.count, el.name, body.len()),
            ));
        }
        if is_vertex {
            sink.begin_vertices(el, layout, el.count);
        }
        for i in 0..el.count {
            let (line_no, line) = lines
                .next()
                .ok_or_else(|| IoError::invalid(path, format!("truncated: expected {} {} records, found {i}", el.count, el.name)))?;
            let mut tok = line.split_whitespace();
            values.clear();
            for (pi, p) in el.properties.iter().enumerate() {
                match p {
                    Property::Scalar { name, .. } => {
                        let v: f64 = super::text::number(tok.next(), path, line_no, name)?;
                        values.push(v);
                    }
                    Property::List { name, .. } => {
                        let n: usize = super::text::number(tok.next(), path, line_no, &format!("{name} length"))?;
                        if face_list == Some(pi) {
                            polygon.clear();
                            for _ in 0..n {
                                polygon.push(super::text::number::<u32>(tok.next(), path, line_no, "vertex index")?);
                            }
                            push_polygon(&mut sink.mesh.faces, &polygon, sink.n_vertices, path, line_no)?;
                        } else {
                            for _ in 0..n {
                                let _: f64 = super::text::number(tok.next(), path, line_no, name)?;
                            }
                        }
                        values.push(f64::NAN);
                    }
                }
            }
            if is_vertex {
                sink.push_vertex(&values, el, layout).map_err(|r| IoError::parse(path, line_no, r))?;
            }
        }
    }
    Ok(sink.finish())
}

/// Encodes a mesh as PLY: `float x y z` (`double` for a mesh with an [`Mesh::origin`]), optional `float nx ny nz`, `uchar red green blue`,
/// `float u v`, and `list uchar int vertex_indices` faces.
pub fn encode(mesh: &Mesh, encoding: Encoding) -> Vec<u8> {
    let n = mesh.points.len();
    let mut out = Vec::with_capacity(256 + n * 32 + mesh.faces.len() * 13);
    let fmt = match encoding {
        Encoding::Ascii => "ascii",
        Encoding::BinaryLittleEndian => "binary_little_endian",
        Encoding::BinaryBigEndian => "binary_big_endian",
    };
    // Positions far from the origin are written as doubles (origin + point), others as floats.
    let xyz = if mesh.has_origin() { "double" } else { "float" };
    let mut head = format!(
        "ply\nformat {fmt} 1.0\ncomment written by transmatch\nelement vertex {n}\nproperty {xyz} x\nproperty {xyz} y\nproperty {xyz} z\n"
    );
    if mesh.normals.is_some() {
        head += "property float nx\nproperty float ny\nproperty float nz\n";
    }
    if mesh.colors.is_some() {
        head += "property uchar red\nproperty uchar green\nproperty uchar blue\n";
    }
    if mesh.uvs.is_some() {
        head += "property float u\nproperty float v\n";
    }
    if !mesh.faces.is_empty() {
        head += &format!("element face {}\nproperty list uchar int vertex_indices\n", mesh.faces.len());
    }
    head += "end_header\n";
    out.extend_from_slice(head.as_bytes());
    let big = encoding == Encoding::BinaryBigEndian;
    let put_f = |out: &mut Vec<u8>, v: f32, first: bool| match encoding {
        Encoding::Ascii => {
            if !first {
                out.push(b' ');
            }
            push_f32(out, v);
        }
        _ => out.extend_from_slice(&if big { v.to_be_bytes() } else { v.to_le_bytes() }),
    };
    for i in 0..n {
        if mesh.has_origin() {
            for (k, c) in mesh.position(i).into_iter().enumerate() {
                match encoding {
                    Encoding::Ascii => {
                        if k > 0 {
                            out.push(b' ');
                        }
                        super::text::push_coord(&mut out, mesh.origin[k], mesh.points[i][k]);
                    }
                    _ => out.extend_from_slice(&if big { c.to_be_bytes() } else { c.to_le_bytes() }),
                }
            }
        } else {
            for (k, &c) in mesh.points[i].iter().enumerate() {
                put_f(&mut out, c, k == 0);
            }
        }
        if let Some(nr) = &mesh.normals {
            for &c in &nr[i] {
                put_f(&mut out, c, false);
            }
        }
        if let Some(col) = &mesh.colors {
            for &c in &col[i] {
                match encoding {
                    Encoding::Ascii => out.extend_from_slice(format!(" {c}").as_bytes()),
                    _ => out.push(c),
                }
            }
        }
        if let Some(uv) = &mesh.uvs {
            for &c in &uv[i] {
                put_f(&mut out, c, false);
            }
        }
        if encoding == Encoding::Ascii {
            out.push(b'\n');
        }
    }
    for f in &mesh.faces {
        match encoding {
            Encoding::Ascii => out.extend_from_slice(format!("3 {} {} {}\n", f[0], f[1], f[2]).as_bytes()),
            _ => {
                out.push(3);
                for &v in f {
                    let v = v as i32;
                    out.extend_from_slice(&if big { v.to_be_bytes() } else { v.to_le_bytes() });
                }
            }
        }
    }
    out
}
