//! Object File Format: `OFF`, `COFF` (per-vertex colour), `NOFF` (per-vertex normal); counts
//! may sit on the header line; zero faces are allowed (the authors' point-cloud sets).
use std::path::Path;

use super::text::{as_text, content_lines, number, point, position, push_coord, push_polygon};
use crate::error::IoError;
use crate::mesh::Mesh;

/// Parses an OFF file in memory.
///
/// # Errors
/// Bad header or counts, truncation, malformed numbers, out-of-range faces, non-finite points.
pub fn parse(bytes: &[u8], path: &Path) -> Result<Mesh, IoError> {
    let text = as_text(bytes);
    let mut lines = content_lines(&text, b'#');
    let (head_line, head) = lines.next().ok_or_else(|| IoError::invalid(path, "empty file"))?;
    let mut tok = head.split_whitespace();
    let magic = tok.next().unwrap_or("");
    let (color, normal) = match magic {
        "OFF" => (false, false),
        "COFF" => (true, false),
        "NOFF" => (false, true),
        "CNOFF" | "NCOFF" => (true, true),
        _ => return Err(IoError::parse(path, head_line, format!("not an OFF file (header {})", crate::error::quote(magic)))),
    };
    let mut counts: Vec<&str> = tok.collect();
    let mut counts_line = head_line;
    if counts.is_empty() {
        let (l, c) = lines.next().ok_or_else(|| IoError::parse(path, head_line + 1, "missing vertex/face counts"))?;
        counts = c.split_whitespace().collect();
        counts_line = l;
    }
    let mut ct = counts.into_iter();
    let nv: usize = number(ct.next(), path, counts_line, "vertex count")?;
    let nf: usize = number(ct.next(), path, counts_line, "face count")?;
    // Each record needs at least a few bytes: refuse counts the file cannot hold.
    if nv.saturating_add(nf) > bytes.len() / 2 + 1 {
        return Err(IoError::parse(
            path,
            counts_line,
            format!("truncated: header declares {nv} vertices and {nf} faces, more than the file can hold"),
        ));
    }
    let mut positions = Vec::with_capacity(nv);
    let mut colors = Vec::new();
    let mut normals = Vec::new();
    for i in 0..nv {
        let (l, line) = lines.next().ok_or_else(|| IoError::invalid(path, format!("truncated: expected {nv} vertices, found {i}")))?;
        let mut tok = line.split_whitespace();
        positions.push(position(&mut tok, path, l)?);
        if normal {
            normals.push(point(&mut tok, path, l)?);
        }
        if color {
            colors.push(super::text::color(&mut tok, path, l, false)?);
        }
    }
    let mut mesh = Mesh::from_positions(&positions);
    let mut polygon = Vec::new();
    for i in 0..nf {
        let (l, line) = lines.next().ok_or_else(|| IoError::invalid(path, format!("truncated: expected {nf} faces, found {i}")))?;
        let mut tok = line.split_whitespace();
        let k: usize = number(tok.next(), path, l, "face size")?;
        polygon.clear();
        for _ in 0..k {
            polygon.push(number::<u32>(tok.next(), path, l, "vertex index")?);
        }
        push_polygon(&mut mesh.faces, &polygon, nv, path, l)?;
    }
    if color {
        mesh.colors = Some(colors);
    }
    if normal {
        mesh.normals = Some(normals);
    }
    Ok(mesh)
}

/// Encodes a mesh as `OFF`, or `COFF` when it has colours.
pub fn encode(mesh: &Mesh) -> Vec<u8> {
    let mut out = Vec::with_capacity(mesh.points.len() * 36 + mesh.faces.len() * 24);
    let magic = if mesh.colors.is_some() { "COFF" } else { "OFF" };
    out.extend_from_slice(format!("{magic}\n{} {} 0\n", mesh.points.len(), mesh.faces.len()).as_bytes());
    for (i, p) in mesh.points.iter().enumerate() {
        for (k, &c) in p.iter().enumerate() {
            if k > 0 {
                out.push(b' ');
            }
            push_coord(&mut out, mesh.origin[k], c);
        }
        if let Some(col) = &mesh.colors {
            out.extend_from_slice(format!(" {} {} {} 255", col[i][0], col[i][1], col[i][2]).as_bytes());
        }
        out.push(b'\n');
    }
    for f in &mesh.faces {
        out.extend_from_slice(format!("3 {} {} {}\n", f[0], f[1], f[2]).as_bytes());
    }
    out
}
