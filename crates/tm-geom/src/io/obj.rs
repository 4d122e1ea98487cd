//! Wavefront OBJ: `v x y z [r g b]`, `vt u v`, `vn x y z`, `f` with `v`, `v/t`, `v//n`, `v/t/n`
//! (negative indices count from the end), polygons fan triangulated. Texture coordinates and
//! normals become per-vertex attributes (the first one a vertex is seen with wins).
use std::path::Path;

use super::text::{as_text, content_lines, number, point, position, push_coord, push_f32, push_polygon};
use crate::error::IoError;
use crate::mesh::Mesh;

/// Resolves a 1-based (or negative, relative) OBJ index against `len` items.
fn resolve(token: &str, len: usize, path: &Path, line: usize, what: &str) -> Result<usize, IoError> {
    let i: i64 = number(Some(token), path, line, what)?;
    let idx = if i > 0 { i - 1 } else { len as i64 + i };
    if i == 0 || idx < 0 || idx >= len as i64 {
        return Err(IoError::parse(path, line, format!("{what} {i} out of range ({len} defined)")));
    }
    Ok(idx as usize)
}

/// Parses an OBJ file in memory.
///
/// # Errors
/// Malformed numbers, out-of-range indices, non-finite coordinates.
pub fn parse(bytes: &[u8], path: &Path) -> Result<Mesh, IoError> {
    let text = as_text(bytes);
    let mut mesh = Mesh::default();
    let mut positions: Vec<[f64; 3]> = Vec::new();
    let mut colors: Vec<[u8; 3]> = Vec::new();
    let mut vts: Vec<[f32; 2]> = Vec::new();
    let mut vns: Vec<[f32; 3]> = Vec::new();
    // Per-vertex attribute index, assigned from face corners.
    let mut uv_of: Vec<Option<usize>> = Vec::new();
    let mut normal_of: Vec<Option<usize>> = Vec::new();
    let mut polygon = Vec::new();
    for (line_no, line) in content_lines(&text, b'#') {
        let mut tok = line.split_whitespace();
        match tok.next() {
            Some("v") => {
                positions.push(position(&mut tok, path, line_no)?);
                let rest: Vec<&str> = tok.collect();
                if rest.len() >= 3 {
                    colors.push(super::text::color(&mut rest.iter().copied(), path, line_no, true)?);
                } else if !colors.is_empty() {
                    return Err(IoError::parse(path, line_no, "vertex without colour among coloured vertices"));
                }
                uv_of.push(None);
                normal_of.push(None);
            }
            Some("vt") => {
                let u: f32 = number(tok.next(), path, line_no, "u")?;
                let v: f32 = tok.next().map(|t| number(Some(t), path, line_no, "v")).transpose()?.unwrap_or(0.0);
                vts.push([u, v]);
            }
            Some("vn") => vns.push(point(&mut tok, path, line_no)?),
            Some("f") => {
                polygon.clear();
                for corner in tok {
                    let mut parts = corner.split('/');
                    let v = resolve(parts.next().unwrap_or(""), positions.len(), path, line_no, "vertex index")?;
                    if let Some(t) = parts.next().filter(|t| !t.is_empty()) {
                        let t = resolve(t, vts.len(), path, line_no, "texture index")?;
                        uv_of[v].get_or_insert(t);
                    }
                    if let Some(n) = parts.next().filter(|n| !n.is_empty()) {
                        let n = resolve(n, vns.len(), path, line_no, "normal index")?;
                        normal_of[v].get_or_insert(n);
                    }
                    polygon.push(v as u32);
                }
                push_polygon(&mut mesh.faces, &polygon, positions.len(), path, line_no)?;
            }
            // Groups, materials, smoothing, lines and free-form data carry nothing we keep.
            _ => {}
        }
    }
    let placed = Mesh::from_positions(&positions);
    (mesh.points, mesh.origin) = (placed.points, placed.origin);
    if !colors.is_empty() {
        mesh.colors = Some(colors);
    }
    if uv_of.iter().any(Option::is_some) {
        mesh.uvs = Some(uv_of.iter().map(|t| t.map_or([0.0, 0.0], |t| vts[t])).collect());
    }
    if normal_of.iter().any(Option::is_some) {
        mesh.normals = Some(normal_of.iter().map(|n| n.map_or([0.0, 0.0, 0.0], |n| vns[n])).collect());
    }
    Ok(mesh)
}

/// Encodes a mesh as OBJ, one `vt`/`vn` per vertex when present.
pub fn encode(mesh: &Mesh) -> Vec<u8> {
    let mut out = Vec::with_capacity(mesh.points.len() * 40 + mesh.faces.len() * 24);
    out.extend_from_slice(b"# written by transmatch\n");
    for (i, p) in mesh.points.iter().enumerate() {
        out.extend_from_slice(b"v");
        for (k, &c) in p.iter().enumerate() {
            out.push(b' ');
            push_coord(&mut out, mesh.origin[k], c);
        }
        if let Some(col) = &mesh.colors {
            for &c in &col[i] {
                // Always with a decimal point: OBJ colours are floats in [0, 1].
                out.extend_from_slice(format!(" {:.6}", c as f32 / 255.0).as_bytes());
            }
        }
        out.push(b'\n');
    }
    if let Some(uvs) = &mesh.uvs {
        for t in uvs {
            out.extend_from_slice(b"vt ");
            push_f32(&mut out, t[0]);
            out.push(b' ');
            push_f32(&mut out, t[1]);
            out.push(b'\n');
        }
    }
    if let Some(ns) = &mesh.normals {
        for n in ns {
            out.extend_from_slice(b"vn");
            for &c in n {
                out.push(b' ');
                push_f32(&mut out, c);
            }
            out.push(b'\n');
        }
    }
    let (t, n) = (mesh.uvs.is_some(), mesh.normals.is_some());
    for f in &mesh.faces {
        out.push(b'f');
        for &v in f {
            let v = v + 1;
            let corner = match (t, n) {
                (false, false) => format!(" {v}"),
                (true, false) => format!(" {v}/{v}"),
                (false, true) => format!(" {v}//{v}"),
                (true, true) => format!(" {v}/{v}/{v}"),
            };
            out.extend_from_slice(corner.as_bytes());
        }
        out.push(b'\n');
    }
    out
}
