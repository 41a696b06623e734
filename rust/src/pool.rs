//! Recycled record buffers.
//!
//! A recorded run writes its arrays (`t`, `q`, `qdot`, `u`, ...) once, straight into the
//! buffers it hands to its caller. Memory freshly mapped from the kernel costs a page fault on
//! the first write of every page, which for the arrays of one long run is a fixed cost of the
//! order of the run itself. So the buffers of results that are no longer used come back here
//! ([`give`], when the Python arrays viewing them are freed) and the next recorded run takes
//! them ([`take`]): memory already mapped and touched. A buffer is taken by exactly one run and
//! viewed by exactly one result, so reuse never shares memory between live results; the values
//! a run writes do not depend on which buffer it writes them to.
//!
//! At most [`MAX_POOLED_BYTES`] are kept (the oldest buffers go first); larger buffers are
//! freed as usual.
//!
//! A buffer freshly allocated (nothing free fits: the first runs of a process) is faulted in by
//! one system call where the kernel offers it (Linux's `MADV_POPULATE_WRITE`), instead of a
//! page fault at the first write of each page inside the run.

use std::sync::{Mutex, PoisonError};

use crate::error::{try_vec, Result};

/// Bytes of free buffers kept for reuse, at most.
pub const MAX_POOLED_BYTES: usize = 64 << 20;

/// Free buffers, oldest first, and their total capacity in bytes.
struct Pool {
    bufs: Vec<Vec<f64>>,
    bytes: usize,
}

static POOL: Mutex<Pool> = Mutex::new(Pool {
    bufs: Vec::new(),
    bytes: 0,
});

fn bytes_of(v: &Vec<f64>) -> usize {
    v.capacity() * std::mem::size_of::<f64>()
}

impl Pool {
    /// The smallest free buffer that holds `len` values and is at most twice as large, emptied.
    fn take(&mut self, len: usize) -> Option<Vec<f64>> {
        if len == 0 {
            return None;
        }
        let best = self
            .bufs
            .iter()
            .enumerate()
            .filter(|(_, b)| b.capacity() >= len && b.capacity() / 2 <= len)
            .min_by_key(|(_, b)| b.capacity())
            .map(|(i, _)| i)?;
        let mut v = self.bufs.remove(best);
        self.bytes -= bytes_of(&v);
        v.clear();
        Some(v)
    }

    /// Keep `v` (unless empty or over the cap), returning the oldest buffers that had to go.
    fn give(&mut self, v: Vec<f64>) -> Vec<Vec<f64>> {
        let bytes = bytes_of(&v);
        if bytes == 0 || bytes > MAX_POOLED_BYTES {
            return vec![v];
        }
        let mut evicted = Vec::new();
        while self.bytes + bytes > MAX_POOLED_BYTES {
            let old = self.bufs.remove(0);
            self.bytes -= bytes_of(&old);
            evicted.push(old);
        }
        self.bytes += bytes;
        self.bufs.push(v);
        evicted
    }
}

fn pool() -> std::sync::MutexGuard<'static, Pool> {
    POOL.lock().unwrap_or_else(PoisonError::into_inner)
}

/// An empty buffer with room for `len` values: the smallest free buffer that holds them (and
/// is at most twice as large), else a new allocation, refused as
/// [`crate::error::Error::OutOfMemory`] naming `field` when the allocator refuses it.
pub fn take(field: &'static str, len: usize) -> Result<Vec<f64>> {
    let reused = pool().take(len);
    match reused {
        Some(v) => Ok(v),
        None => {
            let v = try_vec(field, len)?;
            prefault(&v);
            Ok(v)
        }
    }
}

/// Fresh buffers from this size on are faulted in ahead ([`prefault`]).
const PREFAULT_BYTES: usize = 1 << 18;

/// Ask the kernel to map the whole pages of `v`'s allocation writable now, in one call, rather
/// than one page fault per page at the first writes. Only a hint: the contents are not touched,
/// and a kernel without `MADV_POPULATE_WRITE` (before Linux 5.14) or another system leaves
/// the pages to fault as usual.
fn prefault(v: &Vec<f64>) {
    let bytes = v.capacity() * std::mem::size_of::<f64>();
    if bytes < PREFAULT_BYTES {
        return;
    }
    #[cfg(target_os = "linux")]
    {
        const PAGE: usize = 4096;
        let start = v.as_ptr() as usize;
        // The whole pages inside the allocation only: its first and last page may be shared
        // with other allocations.
        let (a, e) = (start.next_multiple_of(PAGE), (start + bytes) / PAGE * PAGE);
        if e > a {
            // SAFETY: [a, e) lies inside `v`'s allocation, which this process owns;
            // MADV_POPULATE_WRITE only populates page tables, it changes no memory contents.
            // The result is ignored: failure only means the pages fault as usual.
            unsafe {
                libc::madvise(a as *mut libc::c_void, e - a, libc::MADV_POPULATE_WRITE);
            }
        }
    }
}

/// Give a buffer that nothing uses any more back for reuse (freed instead when it is larger
/// than [`MAX_POOLED_BYTES`]; the oldest free buffers are freed to make room).
pub fn give(v: Vec<f64>) {
    let freed = pool().give(v);
    // Freed outside the lock.
    drop(freed);
}

/// Bytes of free buffers held now.
pub fn pooled_bytes() -> usize {
    pool().bytes
}

/// Free every buffer held; returns the bytes freed.
pub fn release() -> usize {
    let (bufs, bytes) = {
        let mut p = pool();
        let bytes = std::mem::take(&mut p.bytes);
        (std::mem::take(&mut p.bufs), bytes)
    };
    drop(bufs);
    bytes
}

#[cfg(test)]
mod tests {
    use super::*;

    fn new_pool() -> Pool {
        Pool {
            bufs: Vec::new(),
            bytes: 0,
        }
    }

    #[test]
    fn a_given_buffer_is_taken_again_empty_by_best_fit() {
        let mut p = new_pool();
        let mut big = Vec::with_capacity(4000);
        big.extend(std::iter::repeat(1.0).take(4000));
        let small: Vec<f64> = Vec::with_capacity(1000);
        let (big_ptr, small_ptr) = (big.as_ptr(), small.as_ptr());
        assert!(p.give(big).is_empty() && p.give(small).is_empty());
        assert_eq!(p.bytes, 5000 * 8);
        let a = p.take(3000).unwrap();
        assert_eq!((a.as_ptr(), a.len()), (big_ptr, 0));
        assert!(a.capacity() >= 3000);
        // 1000 holds 900 and is the smallest that does.
        let b = p.take(900).unwrap();
        assert_eq!(b.as_ptr(), small_ptr);
        assert_eq!(p.bytes, 0);
        // Nothing free.
        assert!(p.take(900).is_none());
    }

    #[test]
    fn a_much_larger_buffer_is_not_taken_for_a_short_run() {
        let mut p = new_pool();
        let _ = p.give(Vec::with_capacity(10_000));
        assert!(p.take(100).is_none());
        assert!(p.take(5_000).is_some());
    }

    #[test]
    fn the_pool_is_capped_and_frees_the_oldest_first() {
        let mut p = new_pool();
        let third = MAX_POOLED_BYTES / 8 / 3;
        let bufs: Vec<Vec<f64>> = (0..4).map(|_| Vec::with_capacity(third)).collect();
        let ptrs: Vec<*const f64> = bufs.iter().map(|b| b.as_ptr()).collect();
        let mut freed = Vec::new();
        for b in bufs {
            freed.extend(p.give(b));
        }
        assert!(p.bytes <= MAX_POOLED_BYTES);
        let held: Vec<*const f64> = p.bufs.iter().map(|b| b.as_ptr()).collect();
        assert_eq!(held, ptrs[1..]);
        assert_eq!(freed.len(), 1);
        assert_eq!(freed[0].as_ptr(), ptrs[0]);
        // Over the cap on its own: not kept.
        assert_eq!(
            p.give(Vec::with_capacity(MAX_POOLED_BYTES / 8 + 1)).len(),
            1
        );
        assert_eq!(p.bufs.len(), 3);
    }

    #[test]
    fn empty_requests_and_buffers_do_not_touch_the_pool() {
        let mut p = new_pool();
        assert_eq!(p.give(Vec::new()).len(), 1);
        assert_eq!(p.bytes, 0);
        let _ = p.give(Vec::with_capacity(8));
        assert!(p.take(0).is_none());
        assert_eq!(p.bytes, 64);
    }

    #[test]
    fn faulting_a_buffer_in_ahead_keeps_its_contents() {
        // Prefaulting is a hint about page tables only: values already written stay (an advice
        // that dropped the pages, like MADV_DONTNEED, would read back zeros).
        let n = 3 * PREFAULT_BYTES / 8 + 123;
        let mut v = Vec::with_capacity(n);
        v.extend((0..n).map(|i| i as f64 + 0.5));
        prefault(&v);
        assert!(v.iter().enumerate().all(|(i, x)| *x == i as f64 + 0.5));
    }

    #[test]
    fn the_process_pool_hands_out_buffers_that_hold_the_request() {
        let v = take("q", 1234).unwrap();
        assert!(v.is_empty() && v.capacity() >= 1234);
        give(v);
    }
}
