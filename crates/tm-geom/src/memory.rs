//! What a run may allocate: a check made before a large allocation, so that a size that cannot
//! fit is refused with a sentence instead of ending the process in an allocation abort.
//!
//! The budget is the smallest of what this process may still map (`RLIMIT_AS` less what it has
//! mapped), its control group's memory limit less its use, and the machine's available memory
//! plus free swap. Where none can be read, there is no budget and every size is accepted.

/// Bytes this process can still expect to allocate, if any limit can be read.
pub fn budget() -> Option<u64> {
    [address_space_left(), cgroup_left(), machine_available()].into_iter().flatten().min()
}

/// Refuses an allocation of about `bytes` for `what` that is above [`budget`].
///
/// # Errors
/// A sentence naming `what`, the estimate and the budget, asking for `fix`.
pub fn check(what: &str, bytes: u128, fix: &str) -> Result<(), String> {
    check_against(what, bytes, budget(), fix)
}

/// [`check`] against a given budget (for tests).
///
/// # Errors
/// As [`check`].
pub fn check_against(what: &str, bytes: u128, budget: Option<u64>, fix: &str) -> Result<(), String> {
    match budget {
        Some(b) if bytes > b as u128 => {
            Err(format!("{what} needs about {}, more than the {} this process can allocate; {fix}", human(bytes), human(b as u128)))
        }
        _ => Ok(()),
    }
}

/// `1.5 GB`, `320 MB`, `3.0e12 GB` for absurd sizes.
pub fn human(bytes: u128) -> String {
    let gb = bytes as f64 / 1e9;
    if gb >= 1e6 {
        format!("{gb:.1e} GB")
    } else if gb >= 1.0 {
        format!("{gb:.1} GB")
    } else {
        format!("{:.0} MB", bytes as f64 / 1e6)
    }
}

#[cfg(unix)]
fn address_space_left() -> Option<u64> {
    let mut lim = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: getrlimit writes into the struct we own; no other memory is touched.
    if unsafe { libc::getrlimit(libc::RLIMIT_AS, &mut lim) } != 0 || lim.rlim_cur == libc::RLIM_INFINITY {
        return None;
    }
    let mapped = status_kib("VmSize:").unwrap_or(0) * 1024;
    // `rlim_t` is u64 on Linux, another width elsewhere.
    #[allow(clippy::unnecessary_cast)]
    let limit = lim.rlim_cur as u64;
    Some(limit.saturating_sub(mapped))
}

#[cfg(not(unix))]
fn address_space_left() -> Option<u64> {
    None
}

/// A `/proc/self/status` field in KiB.
fn status_kib(key: &str) -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    kib_field(&s, key)
}

fn kib_field(text: &str, key: &str) -> Option<u64> {
    text.lines().find_map(|l| l.strip_prefix(key)).and_then(|v| v.split_whitespace().next()?.parse().ok())
}

fn cgroup_left() -> Option<u64> {
    let max: u64 = std::fs::read_to_string("/sys/fs/cgroup/memory.max").ok()?.trim().parse().ok()?;
    let used: u64 = std::fs::read_to_string("/sys/fs/cgroup/memory.current").ok().and_then(|s| s.trim().parse().ok()).unwrap_or(0);
    Some(max.saturating_sub(used))
}

fn machine_available() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/meminfo").ok()?;
    let avail = kib_field(&s, "MemAvailable:")?;
    Some((avail + kib_field(&s, "SwapFree:").unwrap_or(0)) * 1024)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_above_the_budget_are_refused_with_both_figures() {
        let e = check_against("a batch", 12_000_000_000, Some(4_000_000_000), "lower batch_size").unwrap_err();
        assert!(e.contains("12.0 GB") && e.contains("4.0 GB") && e.contains("lower batch_size"), "{e}");
        assert!(check_against("a batch", 3_000_000_000, Some(4_000_000_000), "").is_ok());
        assert!(check_against("a batch", u128::MAX, None, "").is_ok());
    }

    #[test]
    fn the_machine_has_a_readable_budget() {
        if !std::path::Path::new("/proc/meminfo").exists() {
            eprintln!("skipped: no /proc/meminfo on this system");
            return;
        }
        let b = budget().expect("a budget on Linux");
        assert!(b > 1_000_000, "{b}");
        assert_eq!(kib_field("MemAvailable:   2048 kB\n", "MemAvailable:"), Some(2048));
    }
}
