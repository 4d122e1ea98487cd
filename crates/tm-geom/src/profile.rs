//! Wall time per stage of the pipeline (the orientation search, the network, the consistent
//! map, the eigenbases, ZoomOut, the landmarks, the surface fit…), summed over a process's calls
//! since the last [`take`]: what `match -v`, `match --json` and `bench` report. Stages that run
//! side by side (the two shapes' eigenbases) each count their own wall time.
use std::sync::Mutex;
use std::time::Instant;

static STAGES: Mutex<Vec<(&'static str, f64)>> = Mutex::new(Vec::new());

/// Runs `f`, adding its wall time to `stage`.
pub fn time<T>(stage: &'static str, f: impl FnOnce() -> T) -> T {
    let start = Instant::now();
    let out = f();
    add(stage, start.elapsed().as_secs_f64());
    out
}

/// Adds the wall time from its creation to its drop to a stage (for a stage with early returns).
pub struct Timer(&'static str, Instant);

impl Timer {
    /// Starts timing `stage`.
    pub fn new(stage: &'static str) -> Timer {
        Timer(stage, Instant::now())
    }
}

impl Drop for Timer {
    fn drop(&mut self) {
        add(self.0, self.1.elapsed().as_secs_f64());
    }
}

/// Adds `seconds` to `stage`.
pub fn add(stage: &'static str, seconds: f64) {
    let mut stages = STAGES.lock().unwrap_or_else(|e| e.into_inner());
    match stages.iter_mut().find(|(s, _)| *s == stage) {
        Some((_, t)) => *t += seconds,
        None => stages.push((stage, seconds)),
    }
}

/// The stages timed since the last call, in the order they first ran, and a fresh start.
pub fn take() -> Vec<(&'static str, f64)> {
    std::mem::take(&mut *STAGES.lock().unwrap_or_else(|e| e.into_inner()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stages_add_up_in_first_run_order() {
        take();
        let x = time("b", || {
            std::thread::sleep(std::time::Duration::from_millis(5));
            3
        });
        time("a", || ());
        add("b", 1.0);
        let t = take();
        assert_eq!(x, 3);
        assert_eq!(t.iter().map(|s| s.0).collect::<Vec<_>>(), ["b", "a"]);
        assert!(t[0].1 >= 1.005 && t[0].1 < 2.0, "{t:?}");
        assert!(take().is_empty());
    }
}
