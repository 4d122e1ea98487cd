//! Plain point lists (`.xyz`, `.txt`, `.csv`): one point a line, separated by whitespace,
//! commas or semicolons; columns after the third are ignored; `#` starts a comment; a first
//! line whose first field is not a number is taken as a column header.
use std::path::Path;

use super::text::{as_text, content_lines, position, push_coord};
use crate::error::IoError;
use crate::mesh::Mesh;

/// Parses a point list in memory.
///
/// # Errors
/// A line without three numbers, or a non-finite coordinate.
pub fn parse(bytes: &[u8], path: &Path) -> Result<Mesh, IoError> {
    let text = as_text(bytes);
    let mut points = Vec::new();
    for (k, (line_no, line)) in content_lines(&text, b'#').enumerate() {
        let mut tok = line.split(|c: char| c.is_whitespace() || c == ',' || c == ';').filter(|t| !t.is_empty());
        // A header is a first line whose first field is not a number (`nan` and `inf` are
        // numbers: such a point is refused below as non-finite, not dropped as a header).
        if k == 0
            && line
                .split(|c: char| c.is_whitespace() || c == ',' || c == ';')
                .find(|t| !t.is_empty())
                .is_some_and(|t| t.parse::<f64>().is_err())
        {
            continue;
        }
        points.push(position(&mut tok, path, line_no)?);
    }
    Ok(Mesh::from_positions(&points))
}

/// Encodes points, one a line, with `sep` between coordinates.
pub fn encode(mesh: &Mesh, sep: u8) -> Vec<u8> {
    let mut out = Vec::with_capacity(mesh.points.len() * 36);
    for p in &mesh.points {
        for (k, &c) in p.iter().enumerate() {
            if k > 0 {
                out.push(sep);
            }
            push_coord(&mut out, mesh.origin[k], c);
        }
        out.push(b'\n');
    }
    out
}
