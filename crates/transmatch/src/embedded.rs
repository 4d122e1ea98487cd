//! The shipped files compiled into the binary (the default and small models, the body template,
//! the demo pair), so that an installed `transmatch` works from any directory with no checkout
//! around it. They are written once into a cache folder (`$XDG_CACHE_HOME/transmatch`, else
//! `~/.cache/transmatch`, else the temporary folder), under a name that carries their content
//! hash, and read from there like any file.
use std::path::PathBuf;

/// `(path in the repository, contents)` of every embedded file.
const FILES: [(&str, &[u8]); 17] = [
    ("models/paper.safetensors", include_bytes!("../../../models/paper.safetensors")),
    ("models/paper.json", include_bytes!("../../../models/paper.json")),
    ("models/small.safetensors", include_bytes!("../../../models/small.safetensors")),
    ("models/small.json", include_bytes!("../../../models/small.json")),
    ("models/3dcoded.safetensors", include_bytes!("../../../models/3dcoded.safetensors")),
    ("models/lininv.safetensors", include_bytes!("../../../models/lininv.safetensors")),
    ("models/diffnet.safetensors", include_bytes!("../../../models/diffnet.safetensors")),
    ("models/quadruped.safetensors", include_bytes!("../../../models/quadruped.safetensors")),
    ("models/quadruped.json", include_bytes!("../../../models/quadruped.json")),
    ("models/template.ply", include_bytes!("../../../models/template.ply")),
    ("models/template_regions.txt", include_bytes!("../../../models/template_regions.txt")),
    ("models/demo/A.ply", include_bytes!("../../../models/demo/A.ply")),
    ("models/demo/B.ply", include_bytes!("../../../models/demo/B.ply")),
    ("models/demo/B_full.ply", include_bytes!("../../../models/demo/B_full.ply")),
    ("models/demo/B_vertex.txt", include_bytes!("../../../models/demo/B_vertex.txt")),
    ("models/demo/gt_matching_A_to_B.txt", include_bytes!("../../../models/demo/gt_matching_A_to_B.txt")),
    ("models/demo/pair.json", include_bytes!("../../../models/demo/pair.json")),
];

/// FNV-1a over every embedded byte: the cache folder's name, so a binary never reads another
/// build's files.
fn fingerprint() -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for (name, bytes) in FILES {
        for &b in name.as_bytes().iter().chain(bytes) {
            h = (h ^ b as u64).wrapping_mul(0x100_0000_01b3);
        }
    }
    h
}

fn cache_root() -> PathBuf {
    let base = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
        .unwrap_or_else(std::env::temp_dir);
    base.join("transmatch").join(format!("{}-{:016x}", env!("CARGO_PKG_VERSION"), fingerprint()))
}

/// The embedded file (or folder of files) `rel`, the embedded files written into the cache if
/// they are not there yet (all of them: a model's card and the template's regions sit beside
/// them); `None` when nothing of that name is embedded or the cache cannot be written.
pub fn path(rel: &str) -> Option<PathBuf> {
    let known = FILES.iter().any(|(name, _)| *name == rel || name.strip_prefix(rel).is_some_and(|rest| rest.starts_with('/')));
    if !known {
        return None;
    }
    let root = cache_root();
    for (name, bytes) in FILES {
        let dest = root.join(name);
        if std::fs::metadata(&dest).is_ok_and(|m| m.len() == bytes.len() as u64) {
            continue;
        }
        std::fs::create_dir_all(dest.parent()?).ok()?;
        tm_geom::io::write_atomic(&dest, bytes).ok()?;
    }
    Some(root.join(rel))
}

#[cfg(test)]
mod tests {
    #[test]
    fn embedded_files_come_out_whole() {
        let dir = tempfile::tempdir().unwrap();
        // SAFETY: only this test sets the variable, before it reads it.
        unsafe { std::env::set_var("XDG_CACHE_HOME", dir.path()) };
        let demo = super::path("models/demo").unwrap();
        assert_eq!(std::fs::read(demo.join("A.ply")).unwrap(), include_bytes!("../../../models/demo/A.ply"));
        let model = super::path("models/small.safetensors").unwrap();
        assert_eq!(std::fs::read(&model).unwrap().len(), include_bytes!("../../../models/small.safetensors").len());
        assert!(super::path("models/nothing.bin").is_none());
        assert!(model.starts_with(dir.path()));
    }
}
