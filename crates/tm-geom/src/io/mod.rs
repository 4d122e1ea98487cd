//! Shape readers and writers, chosen by file extension.
//!
//! | extension | read | write |
//! |---|---|---|
//! | `.ply` | ascii, binary little/big endian; xyz, normals, colours, uv, polygon faces | binary little endian (or ascii) |
//! | `.obj` | `v` (+ optional rgb), `vt`, `vn`, `f` in every slash form, negative indices | all of it |
//! | `.off` | `OFF`, `COFF`, `NOFF`, zero faces allowed | `OFF` / `COFF` |
//! | `.xyz` `.txt` `.csv` | one point a line, extra columns ignored | one point a line |
//! | `.npy` | `[n, 3]` `f32`/`f64`, either byte order, C or Fortran order | `[n, 3]` `<f4` (`<f8` far from the origin) |
//! | `.glb` | binary glTF 2.0: triangle and point primitives, colours, uv, normals | one mesh: positions, triangles, normals, colours, uv |
//!
//! Coordinates are read in f64; a shape far from the origin for its size (map coordinates) keeps
//! its offset in [`Mesh::origin`] and its points relative to it, and every writer adds it back in
//! f64 (text with full precision, PLY `double`, NPY `<f8`), so a scan at an offset of 1e7 reads
//! and writes to within f32 precision of its own size.
//!
//! Every reader validates what it returns ([`Mesh::validate`]) and never trusts a header
//! count for an allocation: counts are checked against the bytes actually present first.
//! Every writer writes a temporary file beside the destination and renames it, so a file is
//! either written whole or not at all.
use std::io::Write;
use std::path::Path;

use crate::error::IoError;
use crate::mesh::Mesh;

pub mod glb;
pub mod npy;
pub mod obj;
pub mod off;
pub mod ply;
mod text;
pub mod xyz;

/// The labels of a `<stem>_regions.txt` file (one region name a vertex, a name a line; blank
/// lines skipped, names trimmed), in vertex order.
pub fn region_labels(text: &str) -> Vec<&str> {
    text.lines().map(str::trim).filter(|l| !l.is_empty()).collect()
}

/// Shape file formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// Stanford PLY.
    Ply,
    /// Wavefront OBJ.
    Obj,
    /// Object File Format (Geomview).
    Off,
    /// One point per line, whitespace separated (`.xyz`, `.txt`).
    Xyz,
    /// One point per line, comma separated.
    Csv,
    /// NumPy array `[n, 3]`.
    Npy,
    /// Binary glTF 2.0.
    Glb,
}

impl Format {
    /// The format a path's extension names.
    ///
    /// # Errors
    /// [`IoError::UnknownFormat`] for any other extension.
    pub fn from_path(path: &Path) -> Result<Format, IoError> {
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("ply") => Ok(Format::Ply),
            Some("obj") => Ok(Format::Obj),
            Some("off") => Ok(Format::Off),
            Some("xyz") | Some("txt") => Ok(Format::Xyz),
            Some("csv") => Ok(Format::Csv),
            Some("npy") => Ok(Format::Npy),
            Some("glb") => Ok(Format::Glb),
            _ => Err(IoError::UnknownFormat { path: path.to_path_buf() }),
        }
    }
}

/// Reads a shape, choosing the parser by extension.
///
/// # Errors
/// An [`IoError`] naming the file and, for text, the line.
pub fn read_shape(path: &Path) -> Result<Mesh, IoError> {
    let format = Format::from_path(path)?;
    let bytes = std::fs::read(path).map_err(|e| IoError::io(path, e))?;
    parse_shape(&bytes, format, path)
}

/// Parses a shape already in memory; `path` only names it in errors.
///
/// # Errors
/// An [`IoError`] naming `path` and, for text, the line.
pub fn parse_shape(bytes: &[u8], format: Format, path: &Path) -> Result<Mesh, IoError> {
    let mesh = match format {
        Format::Ply => ply::parse(bytes, path)?,
        Format::Obj => obj::parse(bytes, path)?,
        Format::Off => off::parse(bytes, path)?,
        Format::Xyz | Format::Csv => xyz::parse(bytes, path)?,
        Format::Npy => npy::parse(bytes, path)?,
        Format::Glb => glb::parse(bytes, path)?,
    };
    mesh.validate().map_err(|e| IoError::invalid(path, e.to_string()))?;
    Ok(mesh)
}

/// Encodes a shape in a format (PLY as binary little endian).
///
/// # Errors
/// [`IoError::Invalid`] when the mesh breaks its invariants.
pub fn encode_shape(mesh: &Mesh, format: Format, path: &Path) -> Result<Vec<u8>, IoError> {
    mesh.validate().map_err(|e| IoError::invalid(path, format!("refusing to write: {e}")))?;
    Ok(match format {
        Format::Ply => ply::encode(mesh, ply::Encoding::BinaryLittleEndian),
        Format::Obj => obj::encode(mesh),
        Format::Off => off::encode(mesh),
        Format::Xyz => xyz::encode(mesh, b' '),
        Format::Csv => xyz::encode(mesh, b','),
        Format::Npy => npy::encode_mesh(mesh),
        Format::Glb => glb::encode(mesh, path)?,
    })
}

/// Writes a shape in the format its extension names, atomically.
///
/// # Errors
/// Unknown extension, invalid mesh, or an I/O failure.
pub fn write_shape(path: &Path, mesh: &Mesh) -> Result<(), IoError> {
    let format = Format::from_path(path)?;
    let bytes = encode_shape(mesh, format, path)?;
    write_atomic(path, &bytes)
}

/// Writes `bytes` to a temporary file in `path`'s directory, then renames it onto `path`.
///
/// # Errors
/// [`IoError::Io`] naming `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    remove_stale_temporaries(dir, &name);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(IoError::io(path, e));
    }
    Ok(())
}

/// Removes `.NAME.PID.tmp` files that a writer killed between write and rename left beside
/// `dir/NAME`, when process PID is gone (where `/proc` tells; elsewhere nothing is removed).
fn remove_stale_temporaries(dir: &Path, name: &str) {
    remove_stale(dir, &format!(".{name}."), ".tmp");
}

/// Removes the entries of `dir` named `PREFIX<pid>SUFFIX` (files or folders: what a process
/// killed mid-write left) whose process is gone and is not this one, where `/proc` tells;
/// elsewhere nothing is removed.
pub fn remove_stale(dir: &Path, prefix: &str, suffix: &str) {
    if !Path::new("/proc/self").exists() {
        return;
    }
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let file = entry.file_name();
        let Some(pid) = file.to_str().and_then(|f| f.strip_prefix(prefix)).and_then(|r| r.strip_suffix(suffix)) else { continue };
        if pid.parse::<u32>().is_ok_and(|pid| pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists()) {
            let path = entry.path();
            let _ = if path.is_dir() { std::fs::remove_dir_all(&path) } else { std::fs::remove_file(&path) };
        }
    }
}

#[cfg(test)]
mod tests;
