//! Helpers shared by the text readers: numbered lines and number parsing.
use std::path::Path;

use crate::error::IoError;

/// Non-empty, non-comment lines with their 1-based numbers; `comment` starts a comment.
pub(crate) fn content_lines<'a>(text: &'a str, comment: u8) -> impl Iterator<Item = (usize, &'a str)> + 'a {
    text.lines().enumerate().filter_map(move |(i, line)| {
        let line = match line.as_bytes().iter().position(|&b| b == comment) {
            Some(p) => &line[..p],
            None => line,
        };
        let line = line.trim();
        (!line.is_empty()).then_some((i + 1, line))
    })
}

/// Decodes the file as UTF-8 (lossy for stray bytes in comments, which then fail to parse).
pub(crate) fn as_text(bytes: &[u8]) -> std::borrow::Cow<'_, str> {
    String::from_utf8_lossy(bytes)
}

/// Parses one number token; `what` names it in the error.
pub(crate) fn number<T: std::str::FromStr>(token: Option<&str>, path: &Path, line: usize, what: &str) -> Result<T, IoError> {
    let token = token.ok_or_else(|| IoError::parse(path, line, format!("missing {what}")))?;
    token.parse::<T>().map_err(|_| IoError::parse(path, line, format!("cannot read {what} from {}", crate::error::quote(token))))
}

/// Parses three coordinates (f32, for normals) and checks they are finite.
pub(crate) fn point<'a>(tokens: &mut impl Iterator<Item = &'a str>, path: &Path, line: usize) -> Result<[f32; 3], IoError> {
    Ok(position(tokens, path, line)?.map(|c| c as f32))
}

/// Parses three coordinates in f64 (a vertex position) and checks they are finite.
pub(crate) fn position<'a>(tokens: &mut impl Iterator<Item = &'a str>, path: &Path, line: usize) -> Result<[f64; 3], IoError> {
    let mut p = [0f64; 3];
    for (k, c) in p.iter_mut().enumerate() {
        *c = number(tokens.next(), path, line, ["x", "y", "z"][k])?;
        if !c.is_finite() {
            return Err(IoError::parse(path, line, "coordinate is NaN or infinite"));
        }
    }
    Ok(p)
}

/// An RGB colour of three channels, judged together: floats in [0, 1] when any channel is
/// written as a float (`0.5`, `1e-1`) or, with `unit_scale` (OBJ's convention), when all three
/// are at most 1; integers 0..=255 otherwise.
pub(crate) fn color<'a>(
    tokens: &mut impl Iterator<Item = &'a str>,
    path: &Path,
    line: usize,
    unit_scale: bool,
) -> Result<[u8; 3], IoError> {
    let mut raw = [("", 0f64); 3];
    for r in raw.iter_mut() {
        let t = tokens.next();
        *r = (t.unwrap_or(""), number(t, path, line, "colour channel")?);
    }
    let floats = raw.iter().any(|(t, _)| t.contains(['.', 'e', 'E'])) || (unit_scale && raw.iter().all(|&(_, v)| v <= 1.0));
    let (max, scale) = if floats { (1.0, 255.0) } else { (255.0, 1.0) };
    let mut out = [0u8; 3];
    for (o, &(_, v)) in out.iter_mut().zip(&raw) {
        if !(0.0..=max).contains(&v) {
            return Err(IoError::parse(path, line, format!("colour channel {v} out of range (0..={max})")));
        }
        *o = (v * scale).round() as u8;
    }
    Ok(out)
}

/// Fan-triangulates a polygon, checking indices against `n_vertices`.
pub(crate) fn push_polygon(faces: &mut Vec<[u32; 3]>, polygon: &[u32], n_vertices: usize, path: &Path, line: usize) -> Result<(), IoError> {
    if polygon.len() < 3 {
        return Err(IoError::parse(path, line, format!("face has {} vertices, need 3", polygon.len())));
    }
    if let Some(&bad) = polygon.iter().find(|&&v| v as usize >= n_vertices) {
        return Err(IoError::parse(path, line, format!("face index {bad} out of range ({n_vertices} vertices)")));
    }
    for k in 1..polygon.len() - 1 {
        faces.push([polygon[0], polygon[k], polygon[k + 1]]);
    }
    Ok(())
}

/// Formats an f32 with the shortest text that reads back to the same value.
pub(crate) fn push_f32(out: &mut Vec<u8>, v: f32) {
    use std::io::Write;
    let _ = write!(out, "{v}");
}

/// Formats coordinate `v` of a point stored relative to `origin`: as the f32 it is when the
/// origin is zero, else `origin + v` in f64 with as many decimals as `v`'s own precision needs
/// (no more than f64 holds), trailing zeros dropped.
pub(crate) fn push_coord(out: &mut Vec<u8>, origin: f64, v: f32) {
    if origin == 0.0 {
        push_f32(out, v);
        return;
    }
    let x = origin + v as f64;
    let ulp = v.abs().max(f32::MIN_POSITIVE) as f64 * f32::EPSILON as f64;
    let integer_digits = if x.abs() >= 1.0 { x.abs().log10().floor() + 1.0 } else { 0.0 };
    let decimals = (-ulp.log10()).ceil().min(15.0 - integer_digits).max(0.0) as usize;
    let text = format!("{x:.decimals$}");
    let text = if text.contains('.') { text.trim_end_matches('0').trim_end_matches('.') } else { &text };
    out.extend_from_slice(text.as_bytes());
}
