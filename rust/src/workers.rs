//! Worker threads: one shared rayon pool, reused by every call.
//!
//! The pool has as many threads as the largest `threads` asked so far (at least the machine's
//! parallelism); a larger request replaces it (the old pool's threads exit once no call uses
//! it). A call runs on at most `threads` of the pool's workers, each pulling the next item from
//! a shared counter, so concurrency follows `threads` whatever the pool's size. Starting a pool
//! is fallible: a thread the system refuses is an [`Error::Thread`], not a panic. A call made
//! from one of the workers runs on that worker alone, and a child made by `fork` builds its
//! own pool.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, OnceLock, PoisonError};
use std::time::Duration;

use crate::error::{try_vec, Error, Result};

/// How often [`map`] calls its `poll` function while it waits for the workers.
pub const POLL_INTERVAL: Duration = Duration::from_millis(50);

/// Largest `threads` one call may ask for.
pub const MAX_THREADS: usize = 1024;

/// The shared pool and the id of the process that built it: a child made by `fork` inherits the
/// pool but none of its threads, so it builds its own.
static POOL: Mutex<Option<(u32, Arc<rayon::ThreadPool>)>> = Mutex::new(None);

/// The shared pool, with at least `threads` workers (built or replaced when needed).
pub fn pool(threads: usize) -> Result<Arc<rayon::ThreadPool>> {
    if threads == 0 || threads > MAX_THREADS {
        return Err(Error::invalid(
            "threads",
            format!("must be in 1..={MAX_THREADS}, got {threads}"),
        ));
    }
    let pid = std::process::id();
    let mut slot = POOL.lock().unwrap_or_else(PoisonError::into_inner);
    match slot.take() {
        Some((owner, p)) if owner == pid => {
            if p.current_num_threads() >= threads {
                *slot = Some((owner, Arc::clone(&p)));
                return Ok(p);
            }
            // Replaced: its threads end once no run holds it any more.
            drop(p);
        }
        // Inherited through fork: its threads do not exist here, so it is never touched.
        Some(stale) => std::mem::forget(stale),
        None => {}
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let size = threads.max(cores).min(MAX_THREADS);
    let p = rayon::ThreadPoolBuilder::new()
        .num_threads(size)
        .thread_name(|i| format!("ppr_rs-{i}"))
        .build()
        .map_err(|e| Error::Thread {
            message: e.to_string(),
        })?;
    let p = Arc::new(p);
    *slot = Some((pid, Arc::clone(&p)));
    Ok(p)
}

/// Number of threads of the shared pool (0 before the first call).
pub fn pool_size() -> usize {
    let pid = std::process::id();
    POOL.lock()
        .unwrap_or_else(PoisonError::into_inner)
        .as_ref()
        .filter(|(owner, _)| *owner == pid)
        .map_or(0, |(_, p)| p.current_num_threads())
}

/// Counts a worker as finished when dropped (also when its item panicked).
struct Finished<'a>(&'a (Mutex<usize>, Condvar));

impl Drop for Finished<'_> {
    fn drop(&mut self) {
        let (m, cv) = self.0;
        *m.lock().unwrap_or_else(PoisonError::into_inner) += 1;
        cv.notify_all();
    }
}

/// `[f(0), ..., f(n - 1)]` computed in order on the calling thread, with no worker: for work
/// that looks for interruptions by itself.
pub fn map_here<T, F: Fn(usize) -> T>(n: usize, f: F) -> Result<Vec<T>> {
    let mut out = try_vec("results", n)?;
    out.extend((0..n).map(f));
    Ok(out)
}

/// `[f(0), f(1), ..., f(n - 1)]` computed on up to `threads` workers of the shared pool, while
/// the calling thread waits and calls `poll` every [`POLL_INTERVAL`]. When `poll` returns
/// false, no further item is started and the result is [`Error::Cancelled`] (items in flight
/// run to their end: make them look at a cancel flag of their own to stop sooner).
pub fn map<T, F, P>(threads: usize, n: usize, f: F, mut poll: P) -> Result<Vec<T>>
where
    T: Send + Sync,
    F: Fn(usize) -> T + Sync,
    P: FnMut() -> bool,
{
    if threads == 0 {
        return Err(Error::invalid("threads", "must be >= 1"));
    }
    if n == 0 {
        return Ok(Vec::new());
    }
    if rayon::current_thread_index().is_some() {
        // Called from a worker (a run started from inside a run): waiting here for other
        // workers could wait for ever if they all do the same, so this worker does it all.
        return map_here(n, f);
    }
    let mut slots: Vec<OnceLock<T>> = try_vec("results", n)?;
    slots.resize_with(n, OnceLock::new);
    let workers = threads.min(n);
    let pool = pool(workers)?;
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let finished = (Mutex::new(0usize), Condvar::new());
    let (slots_ref, f, next, stop, finished) = (&slots, &f, &next, &stop, &finished);
    pool.in_place_scope(|scope| {
        for _ in 0..workers {
            scope.spawn(move |_| {
                let _done = Finished(finished);
                while !stop.load(Ordering::Relaxed) {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= n {
                        break;
                    }
                    // Each index is handed out once, so the slot is empty.
                    let _ = slots_ref[i].set(f(i));
                }
            });
        }
        loop {
            {
                let (m, cv) = finished;
                let guard = m.lock().unwrap_or_else(PoisonError::into_inner);
                let (guard, _) = cv
                    .wait_timeout_while(guard, POLL_INTERVAL, |done| *done < workers)
                    .unwrap_or_else(PoisonError::into_inner);
                if *guard >= workers {
                    break;
                }
            }
            if !stop.load(Ordering::Relaxed) && !poll() {
                stop.store(true, Ordering::Relaxed);
            }
        }
    });
    let mut out = try_vec("results", n)?;
    for s in slots {
        out.push(s.into_inner().ok_or(Error::Cancelled)?);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn map_keeps_order_and_uses_at_most_threads_workers() {
        let busy = AtomicUsize::new(0);
        let peak = AtomicUsize::new(0);
        let out = map(
            2,
            40,
            |i| {
                let now = busy.fetch_add(1, Ordering::SeqCst) + 1;
                peak.fetch_max(now, Ordering::SeqCst);
                std::thread::sleep(Duration::from_millis(1));
                busy.fetch_sub(1, Ordering::SeqCst);
                i * i
            },
            || true,
        )
        .unwrap();
        assert_eq!(out, (0..40).map(|i| i * i).collect::<Vec<_>>());
        assert!(peak.load(Ordering::SeqCst) <= 2);
        assert!(map(0, 3, |i| i, || true).is_err());
        assert!(map(1, 0, |i| i, || true).unwrap().is_empty());
    }

    #[test]
    fn one_pool_serves_every_thread_count() {
        for t in 1..=6 {
            map(t, 8, |i| i, || true).unwrap();
            assert!(pool_size() >= t);
        }
        let p = pool(3).unwrap();
        assert!(p.current_num_threads() >= 6);
        assert_eq!(pool(0).unwrap_err().field(), "threads");
        assert_eq!(pool(MAX_THREADS + 1).unwrap_err().field(), "threads");
    }

    #[test]
    fn a_map_inside_a_map_runs_on_its_worker() {
        let outer = map(
            2,
            6,
            |i| {
                map(2, 5, |j| i * 10 + j, || true)
                    .unwrap()
                    .iter()
                    .sum::<usize>()
            },
            || true,
        )
        .unwrap();
        assert_eq!(outer, (0..6).map(|i| 50 * i + 10).collect::<Vec<_>>());
    }

    #[test]
    fn a_false_poll_cancels_the_rest() {
        let out = map(
            1,
            1000,
            |i| {
                std::thread::sleep(Duration::from_millis(2));
                i
            },
            || false,
        );
        assert_eq!(out.unwrap_err(), Error::Cancelled);
    }
}
