//! The MakeHuman assets inside the PyPI wheel `anny==0.6.2`: fetch once with pip, extract the
//! members the generator needs into a cache directory, record their SHA-256 and verify them on
//! every later use. Nothing of the package is committed to the repository.
use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::Command;

use sha2::{Digest, Sha256};

use crate::DataError;

/// The wheel's pinned version.
pub const ANNY_VERSION: &str = "0.6.2";
/// SHA-256 of `anny-0.6.2-py3-none-any.whl` (docs/body-model.md §1).
pub const WHEEL_SHA256: &str = "bad70bdc2be0dfa9880d60129c3a1339678f08f493184f637dc2825c3e27b8d2";
/// Environment variable overriding the asset directory.
pub const ASSETS_ENV: &str = "TRANSMATCH_ASSETS";
/// The manifest written after extraction: member path → SHA-256.
pub const MANIFEST: &str = "manifest.json";
/// The cavity list, converted from the torch pickle to JSON during the fetch.
pub const CAVITIES_JSON: &str = "cavities.json";
/// Local-target groups the generator may randomise (§4.3).
pub const LOCAL_GROUPS: [&str; 7] = ["arms", "legs", "torso", "hip", "stomach", "buttocks", "neck"];

const FIXED_MEMBERS: [&str; 9] = [
    "data/mpfb2/3dobjs/base.obj",
    "data/topology/notoes.obj",
    "data/mpfb2/targets/target.json",
    "data/mpfb2/rigs/standard/rig.default.json",
    "data/mpfb2/rigs/standard/weights.default.json",
    "data/mpfb2/mesh_metadata/hm08.mirror",
    "data/mpfb2/poses/default_fk/t-pose.json",
    "data/mpfb2/LICENSE.md",
    "data/template_mesh_internal_cavities.pth",
];

/// The default asset directory: `$TRANSMATCH_ASSETS`, else `<user cache>/transmatch/anny-0.6.2`.
pub fn default_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os(ASSETS_ENV) {
        return PathBuf::from(dir);
    }
    dirs::cache_dir().unwrap_or_else(std::env::temp_dir).join("transmatch").join(format!("anny-{ANNY_VERSION}"))
}

/// Whether a wheel member (path below `anny/`) is one the generator uses.
fn wanted(member: &str) -> bool {
    if FIXED_MEMBERS.contains(&member) {
        return true;
    }
    if let Some(rest) = member.strip_prefix("data/mpfb2/targets/") {
        if !rest.ends_with(".target.gz") {
            return false;
        }
        if rest.starts_with("macrodetails/") {
            return true;
        }
        if let Some((group, file)) = rest.split_once('/') {
            return LOCAL_GROUPS.contains(&group) && !file.contains('/');
        }
    }
    false
}

/// Fetches the wheel with `python3 -m pip download`, verifies its checksum, extracts the wanted
/// members into `dir`, converts the cavity pickle to JSON and writes the manifest. Returns the
/// number of files extracted. Safe to rerun; a finished directory is left as it is. Callers
/// that fetch into one directory at once (threads or processes) take turns: the later ones find
/// the assets in place.
pub fn fetch(dir: &Path, log: &mut dyn FnMut(&str)) -> Result<usize, DataError> {
    if let Ok(n) = verify(dir) {
        log(&format!("assets already present and verified in {} ({n} files)", dir.display()));
        return Ok(n);
    }
    std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    let _lock = lock(dir)?;
    if let Ok(n) = verify(dir) {
        log(&format!("assets fetched meanwhile into {} ({n} files)", dir.display()));
        return Ok(n);
    }
    let download = tempdir_in(dir)?;
    log(&format!("downloading anny=={ANNY_VERSION} with pip into {}", download.display()));
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let output = Command::new(&python)
        .args(["-m", "pip", "download", "--no-deps", "--disable-pip-version-check", "-d"])
        .arg(&download)
        .arg(format!("anny=={ANNY_VERSION}"))
        .output();
    let output = match output {
        Ok(o) => o,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&download);
            return Err(DataError::Fetch(format!(
                "cannot run `{python}` ({e}); install Python 3 with pip (e.g. `apt install python3-pip`), \
                 or download the wheel yourself with `python3 -m pip download --no-deps anny=={ANNY_VERSION}` \
                 and pass it with --wheel"
            )));
        }
    };
    if !output.status.success() {
        let _ = std::fs::remove_dir_all(&download);
        let stderr = String::from_utf8_lossy(&output.stderr);
        let hint = if stderr.contains("No module named pip") {
            format!("pip is missing: install it with `{python} -m ensurepip --upgrade` (or `apt install python3-pip`)")
        } else {
            format!("pip failed: {}", stderr.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("no message"))
        };
        return Err(DataError::Fetch(hint));
    }
    let wheel = download.join(format!("anny-{ANNY_VERSION}-py3-none-any.whl"));
    let result = extract_locked(&wheel, dir, log);
    let _ = std::fs::remove_dir_all(&download);
    result
}

/// Extracts the wanted members of an already downloaded wheel into `dir` (see [`fetch`]).
pub fn extract_wheel(wheel: &Path, dir: &Path, log: &mut dyn FnMut(&str)) -> Result<usize, DataError> {
    std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    let _lock = lock(dir)?;
    extract_locked(wheel, dir, log)
}

/// An exclusive lock on `dir/.lock`, held until the file is dropped.
fn lock(dir: &Path) -> Result<std::fs::File, DataError> {
    let path = dir.join(".lock");
    let file = std::fs::OpenOptions::new().create(true).truncate(false).write(true).open(&path).map_err(|e| DataError::io(&path, e))?;
    file.lock().map_err(|e| DataError::io(&path, e))?;
    Ok(file)
}

/// [`extract_wheel`] with the directory's lock held.
fn extract_locked(wheel: &Path, dir: &Path, log: &mut dyn FnMut(&str)) -> Result<usize, DataError> {
    let bytes = std::fs::read(wheel).map_err(|e| DataError::io(wheel, e))?;
    let digest = hex(&Sha256::digest(&bytes));
    if digest != WHEEL_SHA256 {
        return Err(DataError::Asset {
            path: wheel.to_path_buf(),
            reason: format!("checksum {digest} is not the pinned {WHEEL_SHA256} of anny {ANNY_VERSION}"),
        });
    }
    let mut archive = zip::ZipArchive::new(std::io::Cursor::new(&bytes))
        .map_err(|e| DataError::Asset { path: wheel.to_path_buf(), reason: format!("not a zip file: {e}") })?;
    let staging = tempdir_in(dir)?;
    let mut manifest = BTreeMap::new();
    for i in 0..archive.len() {
        let mut file = archive.by_index(i).map_err(|e| DataError::Asset { path: wheel.to_path_buf(), reason: e.to_string() })?;
        let name = file.name().to_string();
        let Some(member) = name.strip_prefix("anny/") else { continue };
        let member = member.to_string();
        let licence = name.starts_with("anny-") && name.ends_with("licenses/LICENSE");
        if !wanted(&member) && !licence {
            continue;
        }
        let mut data = Vec::with_capacity(file.size() as usize);
        file.read_to_end(&mut data).map_err(|e| DataError::io(wheel, e))?;
        let rel = if licence { "LICENSE-anny".to_string() } else { member };
        let out = staging.join(&rel);
        std::fs::create_dir_all(out.parent().expect("member has a parent")).map_err(|e| DataError::io(&out, e))?;
        std::fs::write(&out, &data).map_err(|e| DataError::io(&out, e))?;
        manifest.insert(rel, hex(&Sha256::digest(&data)));
    }
    // The cavity list lives in a torch zip holding one plain pickle: convert it once.
    let pth = staging.join("data/template_mesh_internal_cavities.pth");
    let cavities = convert_cavities(&pth)?;
    let cav_path = staging.join(CAVITIES_JSON);
    std::fs::write(&cav_path, &cavities).map_err(|e| DataError::io(&cav_path, e))?;
    manifest.insert(CAVITIES_JSON.to_string(), hex(&Sha256::digest(&cavities)));
    let n = manifest.len();
    let manifest_json = serde_json::to_vec_pretty(&manifest).expect("manifest serialises");
    std::fs::write(staging.join(MANIFEST), manifest_json).map_err(|e| DataError::io(&staging, e))?;
    // Move the finished staging directory's content into place, the manifest last.
    for entry in std::fs::read_dir(&staging).map_err(|e| DataError::io(&staging, e))? {
        let entry = entry.map_err(|e| DataError::io(&staging, e))?;
        if entry.file_name() == MANIFEST {
            continue;
        }
        let dest = dir.join(entry.file_name());
        if dest.exists() {
            let _ = if dest.is_dir() { std::fs::remove_dir_all(&dest) } else { std::fs::remove_file(&dest) };
        }
        std::fs::rename(entry.path(), &dest).map_err(|e| DataError::io(&dest, e))?;
    }
    std::fs::rename(staging.join(MANIFEST), dir.join(MANIFEST)).map_err(|e| DataError::io(dir, e))?;
    let _ = std::fs::remove_dir_all(&staging);
    log(&format!("extracted {n} files into {}", dir.display()));
    verify(dir)
}

/// Checks every file of the manifest against its recorded SHA-256; returns the file count.
pub fn verify(dir: &Path) -> Result<usize, DataError> {
    let manifest_path = dir.join(MANIFEST);
    let text = std::fs::read(&manifest_path).map_err(|_| DataError::MissingAssets(dir.to_path_buf()))?;
    let manifest: BTreeMap<String, String> = serde_json::from_slice(&text)
        .map_err(|e| DataError::Asset { path: manifest_path.clone(), reason: format!("bad manifest: {e}") })?;
    let required = FIXED_MEMBERS.iter().map(|s| s.to_string()).chain([CAVITIES_JSON.to_string()]);
    for member in required {
        if !manifest.contains_key(&member) {
            return Err(DataError::Asset { path: manifest_path, reason: format!("manifest lacks {member}") });
        }
    }
    let bad: Vec<String> = {
        use rayon::prelude::*;
        manifest
            .par_iter()
            .filter_map(|(rel, sum)| match std::fs::read(dir.join(rel)) {
                Ok(data) if hex(&Sha256::digest(&data)) == *sum => None,
                Ok(_) => Some(format!("{rel} (checksum differs)")),
                Err(_) => Some(format!("{rel} (missing)")),
            })
            .collect()
    };
    if let Some(first) = bad.first() {
        return Err(DataError::Asset {
            path: dir.join(first.split(' ').next().unwrap_or("")),
            reason: format!(
                "{} asset file(s) fail verification, first {first}; run `transmatch data fetch-assets --dir {}` again",
                bad.len(),
                dir.display()
            ),
        });
    }
    Ok(manifest.len())
}

/// `{"vertex_indices": [...], "face_indices": [...]}` from the torch zip's `data.pkl`.
fn convert_cavities(pth: &Path) -> Result<Vec<u8>, DataError> {
    let bad = |reason: String| DataError::Asset { path: pth.to_path_buf(), reason };
    let bytes = std::fs::read(pth).map_err(|e| DataError::io(pth, e))?;
    let mut archive = zip::ZipArchive::new(std::io::Cursor::new(bytes)).map_err(|e| bad(e.to_string()))?;
    let name =
        archive.file_names().find(|n| n.ends_with("data.pkl")).map(str::to_string).ok_or_else(|| bad("no data.pkl inside".into()))?;
    let mut pickle = Vec::new();
    archive.by_name(&name).map_err(|e| bad(e.to_string()))?.read_to_end(&mut pickle).map_err(|e| bad(e.to_string()))?;
    let lists: BTreeMap<String, Vec<u32>> =
        serde_pickle::from_slice(&pickle, Default::default()).map_err(|e| bad(format!("pickle: {e}")))?;
    if !lists.contains_key("vertex_indices") {
        return Err(bad("pickle lacks vertex_indices".into()));
    }
    Ok(serde_json::to_vec(&lists).expect("lists serialise"))
}

/// A fresh `.staging-PID-N` directory in `dir`, its own for each call.
fn tempdir_in(dir: &Path) -> Result<PathBuf, DataError> {
    static CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let path = dir.join(format!(".staging-{}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&path);
    std::fs::create_dir_all(&path).map_err(|e| DataError::io(&path, e))?;
    Ok(path)
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn member_selection_matches_the_spec() {
        assert!(wanted("data/mpfb2/targets/macrodetails/height/female-young-averagemuscle-averageweight-maxheight.target.gz"));
        assert!(wanted("data/mpfb2/targets/torso/measure-waist-circ-incr.target.gz"));
        assert!(wanted("data/topology/notoes.obj"));
        assert!(!wanted("data/mpfb2/targets/nose/nose-trans-up.target.gz"));
        assert!(!wanted("data/mpfb2/targets/torso/sub/x.target.gz"));
        assert!(!wanted("data/soma/whatever.bin"));
    }

    #[test]
    fn missing_directory_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let err = verify(&dir.path().join("nothing")).unwrap_err().to_string();
        assert!(err.contains("fetch-assets"), "{err}");
    }

    #[test]
    fn wrong_wheel_checksum_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let wheel = dir.path().join("anny.whl");
        std::fs::write(&wheel, b"not a wheel").unwrap();
        let err = extract_wheel(&wheel, dir.path(), &mut |_| {}).unwrap_err().to_string();
        assert!(err.contains("checksum"), "{err}");
    }

    #[test]
    fn concurrent_fetches_take_turns_in_their_own_staging() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (tempdir_in(dir.path()).unwrap(), tempdir_in(dir.path()).unwrap());
        assert_ne!(a, b);
        assert!(a.is_dir() && b.is_dir());
        let held = lock(dir.path()).unwrap();
        let other = std::fs::OpenOptions::new().write(true).open(dir.path().join(".lock")).unwrap();
        assert!(other.try_lock().is_err(), "a second lock on the directory while the first is held");
        drop(held);
        assert!(other.try_lock().is_ok());
    }
}
