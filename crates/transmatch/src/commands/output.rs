//! `--json` and its printing; checks on an output path made before any work: its folder exists, it is not one of the
//! inputs, and it is not a link, a FIFO or a folder that writing would replace.
use std::path::Path;

use anyhow::bail;

/// `--json`, on the commands that print one JSON object on stdout.
#[derive(clap::Args, Debug, Clone, Copy)]
pub struct JsonArg {
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Prints `value` as one line of JSON on stdout.
///
/// # Errors
/// A closed stdout.
pub fn print_json<T: serde::Serialize>(value: &T) -> anyhow::Result<()> {
    use std::io::Write as _;
    writeln!(std::io::stdout(), "{}", serde_json::to_string(value)?)?;
    Ok(())
}

/// Refuses an output that cannot or must not be written.
///
/// # Errors
/// A missing parent folder, an output that is also an input, or an existing output that is
/// not a regular file.
pub fn check(output: &Path, inputs: &[&Path]) -> anyhow::Result<()> {
    let parent = output.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    if !parent.is_dir() {
        bail!("{}: the folder {} does not exist", output.display(), parent.display());
    }
    if let Ok(meta) = std::fs::symlink_metadata(output) {
        if !meta.file_type().is_file() {
            let what = if meta.file_type().is_symlink() {
                "a symbolic link"
            } else if meta.is_dir() {
                "a folder"
            } else {
                "not a regular file"
            };
            bail!("{}: is {what}; refusing to replace it (write to a regular file path)", output.display());
        }
        let out = std::fs::canonicalize(output)?;
        for input in inputs {
            if std::fs::canonicalize(input).is_ok_and(|i| i == out) {
                bail!("{}: is also an input; writing it would replace {} (choose another output)", output.display(), input.display());
            }
        }
    }
    Ok(())
}

/// Refuses an output whose folder cannot be written, before the work that would fill it: a
/// probe file is created in the folder and removed.
///
/// # Errors
/// A folder that does not exist or where no file can be created.
pub fn writable(output: &Path) -> anyhow::Result<()> {
    let parent = output.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let probe = parent.join(format!(".transmatch-write-probe-{}", std::process::id()));
    match std::fs::OpenOptions::new().write(true).create_new(true).open(&probe) {
        Ok(_) => {
            let _ = std::fs::remove_file(&probe);
            Ok(())
        }
        Err(e) => bail!("{}: the folder {} cannot be written ({e}); nothing was run", output.display(), parent.display()),
    }
}

/// Refuses a text output (a correspondence file) named like a shape or a picture, so a map is
/// never written into `out.ply` or `out.png`.
///
/// # Errors
/// An extension of a shape or image format.
pub fn text_only(output: &Path) -> anyhow::Result<()> {
    let ext = output.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    if ["ply", "obj", "off", "npy", "xyz", "png", "jpg", "jpeg"].contains(&ext.as_str()) {
        bail!("{}: a correspondence is a text file, one index a line; name it .txt (not .{ext})", output.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inputs_links_and_missing_folders_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a.ply");
        std::fs::write(&a, b"x").unwrap();
        assert!(check(&a, &[&a]).unwrap_err().to_string().contains("is also an input"));
        let link = dir.path().join("l.ply");
        std::os::unix::fs::symlink(&a, &link).unwrap();
        assert!(check(&link, &[]).unwrap_err().to_string().contains("symbolic link"));
        assert!(check(&dir.path().join("no/out.ply"), &[]).unwrap_err().to_string().contains("does not exist"));
        assert!(check(&dir.path().join("new.ply"), &[&a]).is_ok());
        assert!(check(&a, &[&dir.path().join("other.ply")]).is_ok());
    }
}
