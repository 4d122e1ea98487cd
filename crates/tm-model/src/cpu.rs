//! Running the network on the CPU's threads: independent jobs side by side.
//!
//! At the network's width (64 channels) and the sizes of a training or refinement step, most
//! operations are too small to split between threads: one job on all threads keeps them far from
//! busy. Independent jobs (the two directions of a refinement, the pairs of a training batch, the
//! pairs of a batch run) go faster each on its own share of the threads.
pub use tm_attention::is_flex;

/// Runs `f` on a thread of the current rayon pool (inline when the calling thread is one). The
/// network's parallel operations then start from a pool thread, which takes its share of each at
/// once, instead of the calling thread handing every one of them to the pool and sleeping until
/// it is done: `forward_1k` 0.026 → 0.021 s on 2 cores.
pub fn on_pool<T: Send>(f: impl FnOnce() -> T + Send) -> T {
    if rayon::current_thread_index().is_some() {
        f()
    } else {
        rayon::join(f, || ()).0
    }
}

/// [`on_pool`] for work on the CPU backend (`device` Flex, with or without autodiff); other work
/// runs where it is called (GPU work stays on the calling thread's stream).
pub fn on_flex_pool<T: Send>(device: &burn::prelude::Device, f: impl FnOnce() -> T + Send) -> T {
    if is_flex(device) {
        on_pool(f)
    } else {
        f()
    }
}

/// Runs `jobs` at once, each on its own rayon pool of `threads / jobs` threads (at least one)
/// of the current pool's `threads`, while `meanwhile` runs on the calling thread (e.g. reading
/// the jobs' progress from a channel); the results come back in the jobs' order. `None`, with
/// nothing run, when a pool cannot be made. A job's panic is resumed on the calling thread.
pub fn side_by_side<T: Send, F: FnOnce() -> T + Send>(jobs: Vec<F>, meanwhile: impl FnOnce()) -> Option<Vec<T>> {
    let threads = (rayon::current_num_threads() / jobs.len().max(1)).max(1);
    let pools = (0..jobs.len()).map(|_| rayon::ThreadPoolBuilder::new().num_threads(threads).build().ok()).collect::<Option<Vec<_>>>()?;
    Some(std::thread::scope(|scope| {
        let workers: Vec<_> = pools.iter().zip(jobs).map(|(pool, job)| scope.spawn(move || pool.install(job))).collect();
        meanwhile();
        workers.into_iter().map(|w| w.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic))).collect()
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jobs_run_at_once_on_their_own_threads_and_come_back_in_order() {
        let outer = rayon::ThreadPoolBuilder::new().num_threads(4).build().unwrap();
        let arrived = std::sync::atomic::AtomicUsize::new(0);
        let jobs: Vec<_> = (0..3)
            .map(|k| {
                let arrived = &arrived;
                move || {
                    // Every job waits (up to 10 s) for the others: only jobs running at once all see 3.
                    arrived.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
                    while arrived.load(std::sync::atomic::Ordering::SeqCst) < 3 && std::time::Instant::now() < deadline {
                        std::thread::yield_now();
                    }
                    (k, rayon::current_num_threads(), arrived.load(std::sync::atomic::Ordering::SeqCst))
                }
            })
            .collect();
        let mut ran_meanwhile = false;
        let out = outer.install(|| side_by_side(jobs, || ran_meanwhile = true)).unwrap();
        assert_eq!(out, vec![(0, 1, 3), (1, 1, 3), (2, 1, 3)]);
        assert!(ran_meanwhile);
        let two = outer.install(|| side_by_side(vec![rayon::current_num_threads; 2], || {})).unwrap();
        assert_eq!(two, vec![2, 2]);
    }

    #[test]
    fn on_pool_moves_work_onto_a_pool_thread_and_stays_where_it_is_on_one() {
        assert_eq!(rayon::current_thread_index(), None, "the test runs outside the pool");
        assert!(on_pool(rayon::current_thread_index).is_some());
        let pool = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap();
        let (here, inside) =
            pool.install(|| (rayon::current_thread_index(), on_pool(|| (rayon::current_thread_index(), rayon::current_num_threads()))));
        assert_eq!(inside, (here, 3), "inside a pool on_pool runs inline");
        assert!(std::panic::catch_unwind(|| on_pool(|| -> u8 { panic!("inside") })).is_err(), "a panic reaches the caller");
    }

    #[test]
    #[should_panic(expected = "job failed")]
    fn a_job_panic_reaches_the_caller() {
        let jobs: Vec<Box<dyn FnOnce() + Send>> = vec![Box::new(|| ()), Box::new(|| panic!("job failed"))];
        side_by_side(jobs, || {});
    }
}
